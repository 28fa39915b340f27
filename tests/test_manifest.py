"""The extension's manifest against the pinned requirements (no bpy needed): the zips carry
the wheels the test environments run, for every Python and platform Blender uses."""

import os
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tools"))

from build_extension import pip_download_command, wheel_tags  # noqa: E402

BUNDLED = ("embreex", "xatlas", "numba", "llvmlite", "cffi",
           # The distributed bake's compiled dependencies.
           "markupsafe", "msgpack", "pyyaml")
# One wheel per platform for every Python 3 (OIDN's library, loaded through cffi); one per
# platform for every CPython 3 (the stable ABI, abi3); and one for every platform and Python.
PER_PLATFORM = ("pyoidn",)
STABLE_ABI = ("psutil", "tornado")
ANYWHERE = ("pycparser",
            # dask, distributed and the pure-Python rest of what they import (importlib_metadata,
            # zipp and lazy_importer only on Python 3.11, but harmless on 3.13).
            "dask", "distributed", "click", "cloudpickle", "fsspec", "importlib_metadata", "jinja2", "lazy_importer",
            "locket", "packaging", "partd", "sortedcontainers", "tblib", "toolz", "zict", "zipp")
# What Blender's own Python bundles (and the bpy module requires): the zips must not carry a
# second copy, which the extensions' site-packages, ahead of Blender's on sys.path, would put
# in front of the one Blender ships.
BLENDER_BUNDLES = ("numpy", "requests", "urllib3", "certifi", "idna", "charset_normalizer", "zstandard", "cython",
                   "autopep8", "pycodestyle", "attrs", "cattrs", "typing_extensions", "fastjsonschema", "tomli_w")
# Blender 4.2–5.0 run Python 3.11, Blender 5.1 and later Python 3.13.
PYTHONS = ("cp311", "cp313")
# The manifest's platforms and the wheel platform tags Blender's installer matches to them
# (a macOS `universal2` wheel holds arm64 code too).
PLATFORM_SUFFIXES = {"linux-x64": ("x86_64",), "windows-x64": ("win_amd64",), "macos-arm64": ("arm64", "universal2")}


def pins(filename):
    found = {}
    with open(os.path.join(ROOT, filename)) as f:
        for line in f:
            line = line.split("#")[0].strip()
            if "==" in line:
                name, version = line.split("==")
                found[normalized(name)] = version
    return found


def normalized(name):
    """A distribution's name as wheel file names spell it (PEP 503, `-` and `.` as `_`)."""
    return name.lower().replace("-", "_").replace(".", "_")


def manifest():
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as f:
        return tomllib.load(f)


def test_manifest_wheels_are_the_pinned_versions_for_each_python_and_platform():
    data = manifest()
    wheels = [wheel_tags(os.path.basename(w)) for w in data["wheels"]]
    requirements, latest = pins("requirements.txt"), pins("requirements-latest.txt")
    seen = set()
    for dist, version, python, abi, platforms in wheels:
        # The zips carry exactly what both test suites ran.
        assert version == requirements[dist] == latest[dist], (dist, version)
        assert dist not in BLENDER_BUNDLES, dist
        if dist in ANYWHERE:
            assert "py3" in python.split(".") and (abi, platforms) == ("none", ["any"]), (dist, python, abi, platforms)
            seen.add((dist, "py3", "any"))
            continue
        if dist in PER_PLATFORM:
            assert python == "py3" and abi == "none", (dist, python, abi)
        elif dist in STABLE_ABI:
            # Built for this CPython or an older one: Blender's installer keeps it for all.
            assert abi == "abi3" and python.startswith("cp3") and int(python[3:]) <= 11, (dist, python, abi)
            python = "abi3"
        else:
            assert dist in BUNDLED and python in PYTHONS and abi == python, (dist, python, abi)
        kind = [p for p, suffixes in PLATFORM_SUFFIXES.items() if all(t.endswith(suffixes) for t in platforms)]
        assert len(kind) == 1 and kind[0] in data["platforms"], (dist, platforms)
        seen.add((dist, python, kind[0]))
    expected = ((len(BUNDLED) * len(PYTHONS) + len(PER_PLATFORM) + len(STABLE_ABI)) * len(PLATFORM_SUFFIXES)
                + len(ANYWHERE))
    assert len(seen) == len(wheels) == expected
    assert data["blender_version_min"] == "4.2.0"


def test_pip_download_asks_for_exactly_the_wheel_the_manifest_names():
    name = "numba-0.62.1-cp313-cp313-manylinux2014_x86_64.manylinux_2_17_x86_64.whl"
    args = pip_download_command(name, "wheels")
    assert args[args.index("--python-version") + 1] == "3.13"
    assert args[args.index("--abi") + 1] == "cp313"
    assert [args[i + 1] for i, a in enumerate(args) if a == "--platform"] == [
        "manylinux2014_x86_64", "manylinux_2_17_x86_64"]
    assert "numba==0.62.1" in args and args[args.index("-d") + 1] == "wheels"
    args = pip_download_command("xatlas-0.0.11-cp311-cp311-win_amd64.whl", "w")
    assert args[args.index("--python-version") + 1] == "3.11" and args[args.index("--platform") + 1] == "win_amd64"
    args = pip_download_command("pyoidn-2.5.1.0-py3-none-win_amd64.whl", "w")
    assert args[args.index("--abi") + 1] == "none" and args[args.index("--platform") + 1] == "win_amd64"
    # The stable ABI: pip picks the abi3 build for the oldest Python the zips serve.
    args = pip_download_command("psutil-7.2.2-cp37-abi3-win_amd64.whl", "w")
    assert args[args.index("--python-version") + 1] == "3.11" and args[args.index("--abi") + 1] == "abi3"
    args = pip_download_command("locket-1.0.0-py2.py3-none-any.whl", "w")
    assert args[args.index("--abi") + 1] == "none" and args[args.index("--platform") + 1] == "any"


def test_the_zips_carry_the_whole_pinned_closure_of_distributed():
    """Every distribution `distributed` needs on Python 3.11 or 3.13 (markers evaluated, no
    extras), found from the installed metadata, is in the manifest (or is Blender's)."""
    import importlib.metadata

    from packaging.markers import default_environment
    from packaging.requirements import Requirement

    shipped = {wheel_tags(os.path.basename(w))[0] for w in manifest()["wheels"]}
    needed, queue = set(), ["distributed"]
    while queue:
        dist = normalized(queue.pop())
        if dist in needed:
            continue
        needed.add(dist)
        for text in importlib.metadata.requires(dist) or []:
            requirement = Requirement(text)
            for python in ("3.11", "3.13"):
                environment = dict(default_environment(), python_version=python, python_full_version=python + ".0",
                                   extra="")
                if requirement.marker is None or requirement.marker.evaluate(environment):
                    queue.append(requirement.name)
                    break
    assert {"dask", "distributed", "tornado", "msgpack", "cloudpickle"} <= needed
    assert needed - set(BLENDER_BUNDLES) == needed & shipped, sorted(needed ^ shipped)
