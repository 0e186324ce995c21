"""A small name -> entry registry, the mechanism behind named tasks and named planners.

Gymnasium's registry in miniature: entries are registered once under a name (again only with
``overwrite=True``), listed sorted, and a wrong name raises an error that lists the names that
exist and says how to add one. Pure Python, no imports: every layer may use it.
"""

from __future__ import annotations

from typing import Generic, TypeVar

__all__ = ["Registry"]

T = TypeVar("T")


class Registry(Generic[T]):
    """Entries by name.

    Args:
        kind: what an entry is, for messages (``"task"``, ``"planner"``).
        error: the exception type raised for an unknown name (a ``KeyError`` subclass).
        how_to_add: the call that registers one, for messages.

    Examples:
        >>> r = Registry("colour", KeyError, "register_colour")
        >>> r.add("red", (255, 0, 0))
        (255, 0, 0)
        >>> r.names(), r.get("red")
        (['red'], (255, 0, 0))
    """

    def __init__(self, kind: str, error: type[KeyError], how_to_add: str) -> None:
        self.kind, self.error, self.how_to_add = kind, error, how_to_add
        self._entries: dict[str, T] = {}

    def add(self, name: str, entry: T, *, overwrite: bool = False) -> T:
        """Register ``entry`` under ``name``.

        Raises:
            ValueError: ``name`` is taken and ``overwrite`` is False.
        """
        if name in self._entries and not overwrite:
            raise ValueError(
                f"a {self.kind} named {name!r} is registered already; pass overwrite=True"
            )
        self._entries[name] = entry
        return entry

    def names(self) -> list[str]:
        """The registered names, sorted."""
        return sorted(self._entries)

    def get(self, name: str) -> T:
        """The entry of ``name``.

        Raises:
            KeyError: (``error``) no such name; the message lists the registered ones.
        """
        try:
            return self._entries[name]
        except KeyError:
            raise self.error(
                f"no {self.kind} named {name!r}; registered: {', '.join(self.names())} "
                f"(add one with {self.how_to_add})"
            ) from None

    def __contains__(self, name: object) -> bool:
        return name in self._entries
