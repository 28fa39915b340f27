"""The extension's manifest against the pinned requirements (no bpy needed): the zips carry
the wheels the test environments run, for every Python and platform Blender uses."""

import os
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tools"))

from build_extension import pip_download_command, wheel_tags  # noqa: E402

BUNDLED = ("embreex", "xatlas", "numba", "llvmlite", "cffi")
# One wheel per platform for every Python 3 (OIDN's library, loaded through cffi), and one
# for every platform and Python.
PER_PLATFORM = ("pyoidn",)
ANYWHERE = ("pycparser",)
# Blender 4.2–5.0 run Python 3.11, Blender 5.1 and later Python 3.13.
PYTHONS = ("cp311", "cp313")
# The manifest's platforms and the wheel platform tags Blender's installer matches to them.
PLATFORM_SUFFIXES = {"linux-x64": "x86_64", "windows-x64": "win_amd64", "macos-arm64": "arm64"}


def pins(filename):
    found = {}
    with open(os.path.join(ROOT, filename)) as f:
        for line in f:
            line = line.split("#")[0].strip()
            if "==" in line:
                name, version = line.split("==")
                found[name.lower()] = version
    return found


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
        if dist in ANYWHERE:
            assert (python, abi, platforms) == ("py3", "none", ["any"]), (dist, python, abi, platforms)
            seen.add((dist, python, "any"))
            continue
        if dist in PER_PLATFORM:
            assert python == "py3" and abi == "none", (dist, python, abi)
        else:
            assert dist in BUNDLED and python in PYTHONS and abi == python, (dist, python, abi)
        kind = [p for p, suffix in PLATFORM_SUFFIXES.items() if all(t.endswith(suffix) for t in platforms)]
        assert len(kind) == 1 and kind[0] in data["platforms"], (dist, platforms)
        seen.add((dist, python, kind[0]))
    expected = (len(BUNDLED) * len(PYTHONS) * len(PLATFORM_SUFFIXES) + len(PER_PLATFORM) * len(PLATFORM_SUFFIXES)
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
