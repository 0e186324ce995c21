"""The module paths of ``tissuerl.hardware`` before its split into subpackages, for one release.

``tissuerl.hardware.robot`` and the other flat modules moved into ``control/``, ``ros/``,
``fake/`` and ``env/``. Importing an old path still works: it warns ``DeprecationWarning``
naming the new path and gives a module that re-exports the new one (the same objects).
``python -m tissuerl.hardware.fake_raven`` runs the fake node as before.

Why an import hook and not a file at each old path: a file left there would make git see each
move as a deletion plus a new file, and changes made to the old file on another branch would no
longer follow it to its new place when the branches merge.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings
from types import CodeType, ModuleType

__all__ = ["MOVED", "install"]

_OLD = "tissuerl.hardware."

#: old module path -> new module path (removed in the release after next).
MOVED: dict[str, str] = {
    _OLD + "servo": "tissuerl.hardware.control.servo",
    _OLD + "safety": "tissuerl.hardware.control.safety",
    _OLD + "messages": "tissuerl.hardware.ros.messages",
    _OLD + "graph": "tissuerl.hardware.ros.graph",
    _OLD + "robot": "tissuerl.hardware.ros.link",
    _OLD + "camera": "tissuerl.hardware.ros.camera",
    _OLD + "dry_run": "tissuerl.hardware.ros.dry_run",
    _OLD + "fake_raven": "tissuerl.hardware.fake.node",
    _OLD + "fake_world": "tissuerl.hardware.fake.kinematic_world",
    _OLD + "sim_world": "tissuerl.hardware.fake.sim_world",
    _OLD + "raven_env": "tissuerl.hardware.env.raven_env",
    _OLD + "robot_demos": "tissuerl.hardware.env.demos",
    _OLD + "backend": "tissuerl.hardware.env.backend",
}

#: old paths run with ``python -m``, and the new command.
_RUNNABLE = {_OLD + "fake_raven": "python -m tissuerl.hardware.fake"}

#: old names that left the library (deprecated themselves), served by the old path only.
_EXTRA = {_OLD + "backend": "tissuerl.hardware.env._cli"}

# Module text of an alias. The import-time warning is raised by the loader (so that it points at
# the importing line); under ``python -m`` this text runs as ``__main__`` and warns itself.
_ALIAS = '''\
"""Deprecated alias of :mod:`{new}`."""
import {new} as _new
from {new} import *  # noqa: F403
{extra}

__all__ = list(getattr(_new, "__all__", ()))


def __getattr__(name):
    return getattr(_new, name)


if __name__ == "__main__" and {runnable}:
    import warnings

    warnings.warn({message!r}, DeprecationWarning, stacklevel=1)
    _new.main()
'''


def _message(old: str) -> str:
    new = MOVED[old]
    hint = f" (run it as {_RUNNABLE[old]})" if old in _RUNNABLE else ""
    return f"{old} moved to {new}{hint}; the old path will be removed in the next release"


class _AliasLoader(importlib.abc.Loader):
    def create_module(self, spec: importlib.machinery.ModuleSpec) -> None:
        return None  # the default module object

    def get_code(self, fullname: str) -> CodeType:
        """The alias's code (``runpy`` asks for it under ``python -m``)."""
        extra = f"from {_EXTRA[fullname]} import *  # noqa: F403" if fullname in _EXTRA else ""
        text = _ALIAS.format(
            new=MOVED[fullname],
            extra=extra,
            runnable=fullname in _RUNNABLE,
            message=_message(fullname),
        )
        return compile(text, f"<deprecated alias {fullname}>", "exec")

    def exec_module(self, module: ModuleType) -> None:
        # stacklevel 2 is the import statement: the warnings module skips importlib's frames
        warnings.warn(_message(module.__name__), DeprecationWarning, stacklevel=2)
        exec(self.get_code(module.__name__), vars(module))


class _AliasFinder(importlib.abc.MetaPathFinder):
    """Finds the old paths; asked only after the normal finders found no such file."""

    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MOVED:
            return None
        # the new module's file as origin: ``python -m`` puts it in sys.argv[0], as before
        origin = importlib.util.find_spec(MOVED[fullname]).origin
        return importlib.util.spec_from_loader(fullname, _AliasLoader(), origin=origin)


def install() -> None:
    """Make the old paths importable (once per process; called by ``tissuerl.hardware``)."""
    if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
        sys.meta_path.append(_AliasFinder())
