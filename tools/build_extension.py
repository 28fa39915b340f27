"""Build the extension zips: download the wheels the manifest names, validate, build.

Run by `make extension`.  Uses the `blender_ext.py` command-line tool that the bpy wheel
ships, so no Blender binary is needed.  Writes dist/gibake-<version>-<platform>.zip.
"""

import glob
import os
import subprocess
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# pip's platform tags for each wheel file tag the manifest uses.
PIP_PLATFORMS = {
    "manylinux": ["manylinux_2_28_x86_64", "manylinux2014_x86_64", "manylinux_2_17_x86_64"],
    "win_amd64": ["win_amd64"],
    "macosx": ["macosx_13_0_arm64", "macosx_11_0_arm64"],
}


def blender_ext_tool() -> str:
    import importlib.util

    # Only locate the bpy package; importing it would start Blender for nothing.
    bpy_dir = os.path.dirname(importlib.util.find_spec("bpy").origin)
    found = glob.glob(os.path.join(bpy_dir, "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py"))
    if not found:
        sys.exit("blender_ext.py not found in the bpy wheel")
    return found[0]


def fetch_wheels(manifest):
    os.makedirs(os.path.join(ROOT, "wheels"), exist_ok=True)
    for rel in manifest["wheels"]:
        path = os.path.join(ROOT, rel)
        if os.path.exists(path):
            continue
        name = os.path.basename(path)
        dist, version = name.split("-")[:2]
        kind = next(k for k in PIP_PLATFORMS if k in name)
        args = [sys.executable, "-m", "pip", "download", "--disable-pip-version-check", "-q", "--no-deps",
                "--only-binary=:all:", "--python-version", "3.11", "--implementation", "cp",
                "-d", os.path.dirname(path), f"{dist}=={version}"]
        for platform in PIP_PLATFORMS[kind]:
            args += ["--platform", platform]
        subprocess.run(args, check=True)
        if not os.path.exists(path):
            sys.exit(f"pip did not produce {name}")


def main():
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as f:
        manifest = tomllib.load(f)
    fetch_wheels(manifest)
    tool = blender_ext_tool()
    out = os.path.join(ROOT, "dist")
    os.makedirs(out, exist_ok=True)
    subprocess.run([sys.executable, tool, "validate", ROOT], check=True)
    subprocess.run([sys.executable, tool, "build", "--source-dir", ROOT, "--output-dir", out,
                    "--split-platforms"], check=True)
    for zip_path in sorted(glob.glob(os.path.join(out, "*.zip"))):
        print(f"built {zip_path} ({os.path.getsize(zip_path) / 2**20:.1f} MiB)")


if __name__ == "__main__":
    main()
