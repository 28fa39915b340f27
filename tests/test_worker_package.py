"""core/worker_package.py: a Dask worker imports the package under the client's module name
(in Blender `bl_ext.<repository>.gibake`), from the client's folder or its own `gibake`, and
the plugin that does it reaches workers that cannot import the package yet.  Each case runs
in a fresh interpreter, whose sys.modules nothing else has touched."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("distributed")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Rebuilds the plugin that the test process pickled (argv[1]: its bytes, hex), with the
# checkout's `gibake` hidden unless argv[2] says to keep it, sets it up as a worker would
# and reports what the client's name resolves to.
WORKER = textwrap.dedent('''
    import json, pickle, sys
    data, keep_gibake = bytes.fromhex(sys.argv[1]), sys.argv[2] == "keep"
    if not keep_gibake:
        sys.path[:] = [p for p in sys.path if not p.endswith("devpkg")]
    plugin = pickle.loads(data)
    try:
        plugin.setup(worker=None)
    except ImportError as exc:
        print(json.dumps({"error": str(exc)}))
        raise SystemExit(0)
    import importlib
    cluster = importlib.import_module(plugin.name + ".core.cluster")
    package = sys.modules[plugin.name]
    again = pickle.loads(pickle.dumps(cluster.run_items))
    print(json.dumps({"file": package.__file__, "module": cluster.run_items.__module__,
                      "same_function": again is cluster.run_items, "gibake_imported": "gibake" in sys.modules,
                      "numba_cache": __import__("numba").config.CACHE_DIR,
                      "parent_path": getattr(sys.modules.get(plugin.name.rpartition(".")[0]), "__path__", None)}))
''')


def on_worker(name, directory, keep_gibake):
    from distributed.protocol.pickle import dumps

    from gibake.core.worker_package import package_plugins

    # As Client.register_plugin pickles it; with the checkout hidden the worker can import
    # nothing of this package, so loading the bytes at all shows they carry the class.
    data = dumps(package_plugins(name, directory)[1])
    done = subprocess.run([sys.executable, "-c", WORKER, data.hex(), "keep" if keep_gibake else "hide"],
                          capture_output=True, text=True, timeout=120, cwd="/")
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    assert done.returncode == 0 and lines, done.stdout[-2000:] + done.stderr[-3000:]
    return json.loads(lines[-1])


def test_a_farm_worker_loads_its_own_gibake_under_the_clients_name():
    # The client's folder is not on this machine; the worker's checkout is.
    found = on_worker("bl_ext.farm.gibake", "/nonexistent/gibake", keep_gibake=True)
    assert found["module"] == "bl_ext.farm.gibake.core.cluster" and found["same_function"], found
    assert os.path.realpath(found["file"]) == os.path.join(ROOT, "__init__.py"), found
    # Loaded afresh under that name, not an alias of the worker's `gibake` modules, and
    # with numba's cache away from the checkout's, whose kernels name `gibake` modules.
    assert not found["gibake_imported"] and found["parent_path"] == [], found
    assert found["numba_cache"].endswith("gibake-numba-bl_ext.farm.gibake"), found


def test_a_local_worker_loads_the_clients_folder():
    found = on_worker("bl_ext.user_default.gibake", ROOT, keep_gibake=False)
    assert found["file"] == os.path.join(ROOT, "__init__.py") and found["same_function"], found
    assert not found["numba_cache"], found  # the client's folder under the client's name: its cache beside it


def test_a_worker_without_the_package_is_one_clear_error():
    found = on_worker("bl_ext.farm.gibake", "/nonexistent/gibake", keep_gibake=False)
    assert "cannot import gibake (as 'bl_ext.farm.gibake')" in found["error"] and "make worker" in found["error"]


def test_the_scheduler_plugin_makes_the_clients_name_importable_on_the_scheduler():
    from distributed.protocol.pickle import dumps

    from gibake.core.worker_package import package_plugins

    data = dumps(package_plugins("bl_ext.farm.gibake", "/nonexistent/gibake")[0])
    code = ("import asyncio, pickle, sys; plugin = pickle.loads(bytes.fromhex(sys.argv[1])); "
            "asyncio.run(plugin.start(None)); import bl_ext.farm.gibake.core.cluster as c; print(c.__name__)")
    done = subprocess.run([sys.executable, "-c", code, data.hex()], capture_output=True, text=True, timeout=120,
                          cwd="/")
    assert done.stdout.strip() == "bl_ext.farm.gibake.core.cluster", done.stdout + done.stderr[-3000:]


def test_a_client_in_the_project_environment_needs_nothing_new():
    found = on_worker("gibake", ROOT, keep_gibake=True)
    assert found["module"] == "gibake.core.cluster" and found["gibake_imported"], found
