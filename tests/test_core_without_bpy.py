"""core/ must run without Blender: import every module with bpy made unimportable."""

import os
import pkgutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def core_modules():
    import gibake.core

    return sorted(f"gibake.core.{m.name}" for m in pkgutil.iter_modules(gibake.core.__path__))


def test_every_core_module_imports_without_bpy():
    modules = core_modules()
    assert "gibake.core.bake" in modules and len(modules) >= 10
    code = (
        "import sys; sys.modules['bpy'] = None\n"  # any `import bpy` now raises ImportError
        "import importlib\n"
        f"for name in {modules!r}: importlib.import_module(name)\n"
        "assert sys.modules['bpy'] is None\n"
        "print('ok')"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


def test_no_core_source_mentions_bpy_imports():
    core = os.path.join(ROOT, "core")
    for name in os.listdir(core):
        if name.endswith(".py"):
            with open(os.path.join(core, name), encoding="utf-8") as f:
                for line in f:
                    stripped = line.strip()
                    assert not stripped.startswith(("import bpy", "from bpy")), (name, line)
