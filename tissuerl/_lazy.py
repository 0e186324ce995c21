"""Lazy package exports: a name loads its submodule on first use.

``import tissuerl`` must stay light (no MuJoCo, GL or ROS), rospy allows one node per process
and imports only under Debian's Python, and the fake robot node draws with
:mod:`tissuerl.vision.synthetic` without wanting torch: a package ``__init__`` that imported
its modules eagerly would make each of these heavy, or impossible. ``tissuerl``,
``tissuerl.vision``, ``tissuerl.demos`` and ``tissuerl.hardware`` export through this.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(
    package: str, where: Mapping[str, str], names: Iterable[str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """Module ``__getattr__`` and ``__dir__`` that import ``package.where[name]`` on first use.

    Args:
        package: the package's ``__name__``.
        where: public name -> submodule path relative to ``package`` (e.g. ``"ros.link"``).
        names: the package's ``__all__``.

    Returns:
        ``(__getattr__, __dir__)`` to assign in the package's namespace.

    Examples:
        >>> __getattr__, __dir__ = lazy_exports(__name__, _WHERE, __all__)  # doctest: +SKIP
    """
    listed = sorted(names)
    missing = set(listed) - set(where)
    if missing:
        raise ValueError(f"{package}: no submodule given for {sorted(missing)}: add them to _WHERE")

    def __getattr__(name: str) -> Any:
        if name not in where:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{where[name]}"), name)
        vars(importlib.import_module(package))[name] = value  # later look-ups skip this hook
        return value

    def __dir__() -> list[str]:
        return listed

    return __getattr__, __dir__
