"""This package on a Dask cluster's workers, under the module name it has here.

Tasks, the scene payload and the values that come back are pickled by reference to the
modules that define them: `gibake.core.cluster.run_items` when the bake runs from the
project's environment, `bl_ext.user_default.gibake.core.cluster.run_items` when it runs
from the extension installed in Blender (`bl_ext.<repository>.<id>`: a package Blender
builds at start-up, which no plain Python process has).  A worker is a plain Python
process: `dask worker` from the project's environment, Blender's own Python with the
extension's wheels, or a `local:N` worker process that Blender spawned.  The scheduler
unpickles the tasks too.  So before a bake, the scheduler and every worker get a plugin
that makes the client's module name importable there, from the first of:

1. the name itself, if the worker can already import it;
2. the client's package folder, if the worker sees it (a `local:N` worker, or a farm whose
   machines have the extension at the same path);
3. the process's own `gibake` (the project's checkout on `make worker`, or
   `<extensions>/<repository>` on the worker's PYTHONPATH).

The package is loaded from that folder under the client's name, with empty parent
packages for `bl_ext` and the repository, so the worker's modules carry the client's
names and whatever they return unpickles on the client.  In the third case the files are
loaded under a name other than their own, so numba caches their kernels elsewhere.  A process with none of the three
fails the plugin's set-up, which the client reports as one clear error.

The plugins' classes and the function they call are defined inside `package_plugins` and
import only the standard library, so that they are shipped by value (cloudpickle) to
processes that cannot yet import this package, which is the point of the plugins.
"""

import os

# The package's name and folder in this process: the parent of this `core` package.
PACKAGE_NAME = __package__.rpartition(".")[0]
PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def package_plugins(name: str = PACKAGE_NAME, directory: str = PACKAGE_DIR):
    """(a distributed SchedulerPlugin, a WorkerPlugin) that make package `name` importable
    on the scheduler, which unpickles the tasks it is sent, and on each worker (this
    package by default), loading it from `directory` or the process's own `gibake`."""
    from distributed.diagnostics.plugin import SchedulerPlugin, WorkerPlugin

    def ensure_importable(name, directory):
        """Make `name` importable in this process (see the module's docstring); returns
        the folder it is loaded from, or None when it already was."""
        import importlib.util
        import os
        import sys
        import types

        def findable(module_name):
            if module_name in sys.modules:
                return True
            try:
                return importlib.util.find_spec(module_name) is not None
            except (ImportError, ValueError):
                return False

        if findable(name):
            return None
        source = directory if os.path.isfile(os.path.join(directory, "__init__.py")) else None
        if source is None and name != "gibake" and findable("gibake"):
            locations = importlib.util.find_spec("gibake").submodule_search_locations
            source = list(locations)[0] if locations else None
            # numba's cached kernels name the module they were compiled in, and the cache
            # sits beside the source: files loaded under a second name get a cache of their
            # own, or each name would find kernels that import the other.
            import tempfile

            cache = os.path.join(tempfile.gettempdir(), f"gibake-numba-{name}")
            if "numba" in sys.modules:
                sys.modules["numba"].config.CACHE_DIR = cache
            else:
                os.environ["NUMBA_CACHE_DIR"] = cache
        if source is None:
            raise ImportError(f"{os.uname().nodename} pid {os.getpid()} cannot import gibake (as '{name}'): "
                              f"start the scheduler and workers from the project's environment (`make scheduler`, "
                              f"`make worker`), or with the extension's folder (<extensions>/<repository>) and its "
                              f"wheels' site-packages on PYTHONPATH")
        parts = name.split(".")
        for depth in range(1, len(parts)):
            parent = ".".join(parts[:depth])
            if parent not in sys.modules:
                stub = types.ModuleType(parent)
                stub.__path__ = []
                sys.modules[parent] = stub
        spec = importlib.util.spec_from_file_location(name, os.path.join(source, "__init__.py"),
                                                      submodule_search_locations=[source])
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
        if len(parts) > 1:
            setattr(sys.modules[".".join(parts[:-1])], parts[-1], module)
        return source

    class PackageOnScheduler(SchedulerPlugin):
        def __init__(self, name, directory):
            self.name = name
            self.directory = directory

        async def start(self, scheduler=None):
            ensure_importable(self.name, self.directory)

    class PackageOnWorker(WorkerPlugin):
        idempotent = False

        def __init__(self, name, directory):
            self.name = name
            self.directory = directory

        def setup(self, worker=None):
            ensure_importable(self.name, self.directory)

    return PackageOnScheduler(name, directory), PackageOnWorker(name, directory)
