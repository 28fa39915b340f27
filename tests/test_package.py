"""The extension as users get it: validate and build the zip, install it into a clean
Blender user folder through the bpy module, enable it and bake with it."""

import glob
import os
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("bpy")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

INSTALL_AND_BAKE = textwrap.dedent('''
    import sys


    def main():
        import numpy as np, bpy

        zip_path, out = sys.argv[1], sys.argv[2]
        assert bpy.ops.extensions.package_install_files(
            filepath=zip_path, repo="user_default", enable_on_install=True) == {"FINISHED"}
        assert "bl_ext.user_default.gibake" in bpy.context.preferences.addons
        import bl_ext.user_default.gibake as installed
        assert installed.__file__.startswith(bpy.utils.user_resource("EXTENSIONS"))
        # The test environment has its own embreex, xatlas, numba and llvmlite, ahead of the
        # folder the zip's wheels were unpacked into; a Blender has only the latter, so look
        # there first, and check below that the bake ran on them.
        wheels_dir = next(p for p in sys.path if p.startswith(bpy.utils.user_resource("EXTENSIONS")))
        sys.path.remove(wheels_dir)
        sys.path.insert(0, wheels_dir)
        # The bpy module starts with the default scene: a cube, a camera and a light.
        bpy.ops.mesh.primitive_plane_add(size=6, location=(0, 0, -1))
        scene = bpy.context.scene
        scene.gibake.resolution = 32
        scene.gibake.samples = 16
        scene.gibake.output_dir = out
        assert bpy.ops.gibake.bake() == {"FINISHED"}
        for name in ("embreex", "xatlas", "numba", "llvmlite"):
            assert sys.modules[name].__file__.startswith(wheels_dir), sys.modules[name].__file__
        image = bpy.data.images["Cube_gibake_ao"]
        pixels = np.empty(32 * 32 * 4, np.float32)
        image.pixels.foreach_get(pixels)
        assert pixels[3::4].max() == 1.0
        local_pixels = {}
        for name in ("Cube", "Plane"):
            local_pixels[name] = np.empty(32 * 32 * 4, np.float32)
            bpy.data.images[name + "_gibake_ao"].pixels.foreach_get(local_pixels[name])
        nodes = bpy.data.objects["Cube"].material_slots[0].material.node_tree.nodes
        assert "GIBake" in nodes
        assert bpy.ops.gibake.remove_lightmaps() == {"FINISHED"}
        assert "GIBake" not in nodes
        # The denoiser comes from the zip too: a bake with it loads pyoidn from the wheels.
        scene.gibake.denoise = True
        assert bpy.ops.gibake.bake() == {"FINISHED"}
        for name in ("pyoidn", "cffi", "pycparser"):
            assert sys.modules[name].__file__.startswith(wheels_dir), sys.modules[name].__file__
        scene.gibake.denoise = False
        # The panel's Cluster setting, local:1: a Dask worker process spawned with this
        # process's Python and sys.path, with dask and distributed from the zip's wheels and
        # none of the checkout's (its `gibake` leaves the path, so the worker can only load the
        # installed folder, as `bl_ext.user_default.gibake`: core/worker_package.py).
        sys.path[:] = [p for p in sys.path if not p.endswith("devpkg")]
        scene.gibake.cluster = "local:1"
        assert bpy.ops.gibake.bake() == {"FINISHED"}
        for name in ("dask", "distributed", "tornado", "msgpack", "psutil", "yaml", "cloudpickle", "toolz"):
            assert sys.modules[name].__file__.startswith(wheels_dir), sys.modules[name].__file__
        for name in ("Cube", "Plane"):
            pixels = np.empty(32 * 32 * 4, np.float32)
            bpy.data.images[name + "_gibake_ao"].pixels.foreach_get(pixels)
            assert np.array_equal(pixels, local_pixels[name]), (name, np.abs(pixels - local_pixels[name]).max())
        scene.gibake.cluster = ""
        from bl_ext.user_default.gibake.core.cluster import connect
        session = connect("local:1")
        try:
            where = session.client.run(worker_modules)
        finally:
            session.close()
        (package, distributed_file, embreex_file), = where.values()
        assert package == installed.__file__, package
        assert distributed_file.startswith(wheels_dir) and embreex_file.startswith(wheels_dir), where
        # `blender -b FILE --command gibake bake ...` runs the handler the extension registered
        # (the bpy module parses no command line, so the handler is called as Blender would).
        from bl_ext.user_default.gibake.addon import registration
        assert registration._cli_handle is not None
        assert registration._cli_handler(["bake", "--objects", "Cube", "--resolution", "16", "--samples", "8",
                                          "--out", out + "/cli", "--quiet"]) == 0
        # Disable and enable again: unregister and register run twice without errors.
        import addon_utils
        for _ in range(2):
            addon_utils.disable("bl_ext.user_default.gibake")
            assert not hasattr(bpy.types.Scene, "gibake")
            assert registration._cli_handle is None
            addon_utils.enable("bl_ext.user_default.gibake")
            assert hasattr(bpy.types.Scene, "gibake")
            assert registration._cli_handle is not None
        print("INSTALLED-OK")


    def worker_modules():
        """On a worker: where the installed package, distributed and embreex came from."""
        import importlib

        tracer = importlib.import_module("bl_ext.user_default.gibake.core.tracer")
        import distributed, embreex

        package = sys.modules["bl_ext.user_default.gibake"]
        assert tracer.__name__.startswith(package.__name__)
        return package.__file__, distributed.__file__, embreex.__file__


    if __name__ == "__main__":
        main()
''')


@pytest.fixture(scope="module")
def built_zips():
    done = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "build_extension.py")],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    zips = sorted(glob.glob(os.path.join(ROOT, "dist", "gibake-*-*.zip")))
    return {os.path.basename(z).rsplit("-", 1)[1][:-4]: z for z in zips}


def test_build_makes_one_zip_per_platform_without_tests(built_zips):
    import zipfile

    assert set(built_zips) == {"linux_x64", "windows_x64", "macos_arm64"}
    for platform, path in built_zips.items():
        names = zipfile.ZipFile(path).namelist()
        assert "blender_manifest.toml" in names and "core/bake.py" in names
        assert not any(n.startswith(("tests/", "sample_blends/", "bench/", "tools/", ".")) for n in names)
        wheels = [n for n in names if n.endswith(".whl")]
        # Per Python, 3.11 (Blender 4.2–5.0) and 3.13 (5.1 on): embreex, xatlas, numba,
        # llvmlite, cffi, and the cluster's MarkupSafe, msgpack and PyYAML; one build for
        # every CPython 3 (abi3): psutil and tornado; one for every Python 3: the denoiser's
        # pyoidn and the pure-Python rest (pycparser; dask, distributed and theirs).
        tags = set()
        for wheel in wheels:
            dist, _, python, abi = os.path.basename(wheel).split("-")[:4]
            tags.add((dist, "abi3" if abi == "abi3" else "py3" if "py3" in python.split(".") else python))
        per_python = ("embreex", "xatlas", "numba", "llvmlite", "cffi", "markupsafe", "msgpack", "pyyaml")
        pure = ("pycparser", "dask", "distributed", "click", "cloudpickle", "fsspec", "importlib_metadata", "jinja2",
                "lazy_importer", "locket", "packaging", "partd", "sortedcontainers", "tblib", "toolz", "zict", "zipp")
        expected = ({(dist, python) for dist in per_python for python in ("cp311", "cp313")}
                    | {("psutil", "abi3"), ("tornado", "abi3"), ("pyoidn", "py3")} | {(dist, "py3") for dist in pure})
        assert len(wheels) == len(expected) == 36 and tags == expected, (platform, sorted(tags ^ expected))


def test_install_enable_and_bake_in_clean_user_folder(built_zips, tmp_path):
    script = tmp_path / "install.py"
    script.write_text(INSTALL_AND_BAKE)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    done = subprocess.run([sys.executable, str(script), built_zips["linux_x64"], str(tmp_path / "maps")],
                          capture_output=True, text=True, timeout=600, env=env, cwd=str(tmp_path))
    assert "INSTALLED-OK" in done.stdout, done.stdout[-3000:] + done.stderr[-3000:]
    # The wheels of this Python were unpacked into the user folder's own site-packages, and
    # only those: the zip carries 3.11 and 3.13 builds of each.
    python = f"python{sys.version_info[0]}.{sys.version_info[1]}"
    site = tmp_path / "user" / "extensions" / ".local" / "lib" / python / "site-packages"
    tag = f"cpython-{sys.version_info[0]}{sys.version_info[1]}"
    assert glob.glob(str(site / "embreex" / f"*.{tag}-*.so")), sorted(os.listdir(site))
    assert not [p for p in glob.glob(str(site / "**" / "*.cpython-*.so"), recursive=True) if tag not in p]
    assert (tmp_path / "maps" / "Cube_gibake_ao.exr").exists()
    assert (tmp_path / "maps" / "cli" / "Cube.exr").exists()
