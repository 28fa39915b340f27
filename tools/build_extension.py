"""Build the extension zips: download the wheels the manifest names, validate, build.

Run by `make extension`.  Uses the `blender_ext.py` command-line tool that the bpy wheel
ships, so no Blender binary is needed.  Writes dist/gibake-<version>-<platform>.zip, one
per platform, each with the wheels of every Python version the manifest lists (3.11 for
Blender 4.2–5.0, 3.13 for 5.1 on; `py3` wheels serve both): Blender's installer keeps
those of its own Python.
"""

import glob
import os
import subprocess
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def wheel_tags(filename: str):
    """(distribution, version, python tag, abi tag, platform tags) of a wheel file name.

    `{distribution}-{version}(-{build})?-{python}-{abi}-{platform}.whl`; the platform part
    may join several tags with dots (`manylinux_2_17_x86_64.manylinux2014_x86_64`).
    """
    parts = filename[:-len(".whl")].split("-")
    if not filename.endswith(".whl") or len(parts) not in (5, 6):
        raise ValueError(f"not a wheel file name: {filename}")
    return parts[0], parts[1], parts[-3], parts[-2], parts[-1].split(".")


def pip_download_command(filename: str, dest: str) -> list:
    """A `pip download` that fetches exactly this wheel: its Python, ABI and platform
    tags are read off the file name, so any Python can build every platform's zip."""
    dist, version, python_tag, abi_tag, platforms = wheel_tags(filename)
    if python_tag.startswith("cp") and python_tag[2:].isdigit() and abi_tag == "abi3":
        # CPython's stable ABI: one build for the tagged version and every later one, which
        # pip selects for the oldest Python the zips serve.
        python_version = "3.11"
    elif python_tag.startswith("cp") and python_tag[2:].isdigit():
        digits = python_tag[2:]
        python_version = f"{digits[0]}.{digits[1:]}"
    elif "py3" in python_tag.split(".") and abi_tag == "none":
        # One wheel for every Python 3 (pure Python, or a library loaded through cffi/ctypes;
        # `py2.py3` for some pure ones): any Python 3 version selects it.
        python_version = "3.11"
    else:
        raise ValueError(f"{filename}: only CPython, abi3 or py3-none wheels are expected, not {python_tag}-{abi_tag}")
    args = [sys.executable, "-m", "pip", "download", "--disable-pip-version-check", "-q", "--no-deps",
            "--only-binary=:all:", "--implementation", "cp", "--python-version", python_version,
            "--abi", abi_tag, "-d", dest, f"{dist}=={version}"]
    for platform in platforms:
        args += ["--platform", platform]
    return args


def blender_ext_tool() -> str:
    import importlib.util

    # Only locate the bpy package; importing it would start Blender for nothing.
    bpy_dir = os.path.dirname(importlib.util.find_spec("bpy").origin)
    found = glob.glob(os.path.join(bpy_dir, "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py"))
    if not found:
        sys.exit("blender_ext.py not found in the bpy wheel")
    return found[0]


def fetch_wheels(manifest):
    """Download the manifest's wheels into wheels/ and remove any other wheel there: the
    build packs every file of the folder, so a wheel left from older pins would ship too."""
    folder = os.path.join(ROOT, "wheels")
    os.makedirs(folder, exist_ok=True)
    wanted = {os.path.normpath(os.path.join(ROOT, rel)) for rel in manifest["wheels"]}
    for stale in glob.glob(os.path.join(folder, "*.whl")):
        if os.path.normpath(stale) not in wanted:
            os.remove(stale)
    for rel in manifest["wheels"]:
        path = os.path.join(ROOT, rel)
        if os.path.exists(path):
            continue
        subprocess.run(pip_download_command(os.path.basename(path), os.path.dirname(path)), check=True,
                       timeout=900)
        if not os.path.exists(path):
            sys.exit(f"pip did not produce {os.path.basename(path)}")


def main():
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as f:
        manifest = tomllib.load(f)
    fetch_wheels(manifest)
    tool = blender_ext_tool()
    out = os.path.join(ROOT, "dist")
    os.makedirs(out, exist_ok=True)
    subprocess.run([sys.executable, tool, "validate", ROOT], check=True, timeout=300)
    subprocess.run([sys.executable, tool, "build", "--source-dir", ROOT, "--output-dir", out,
                    "--split-platforms"], check=True, timeout=600)
    for zip_path in sorted(glob.glob(os.path.join(out, "*.zip"))):
        print(f"built {zip_path} ({os.path.getsize(zip_path) / 2**20:.1f} MiB)")


if __name__ == "__main__":
    main()
