"""A registry of plug-in classes by name: scene codecs and modalities, motion modalities, methods."""

from __future__ import annotations

from typing import Any, TypeVar

from nfmp.errors import ConfigError

T = TypeVar("T")


class Registry(dict[str, type[Any]]):
    """Classes by their ``name`` attribute; :meth:`lookup` refuses an unknown name, listing the known ones.

    ``kind`` names what is registered in error messages (e.g. ``scene modality``).
    """

    def __init__(self, kind: str) -> None:
        super().__init__()
        self.kind = kind

    def register(self, cls: type[T]) -> type[T]:
        """Class decorator (or call) that makes ``cls`` known by its ``name``; returns it unchanged."""
        self[cls.name] = cls
        return cls

    def lookup(self, name: str) -> type[Any]:
        """The class registered as ``name``, or a :class:`ConfigError` listing the known names."""
        if name not in self:
            raise ConfigError(f"unknown {self.kind} {name!r}; known: {', '.join(self)}")
        return self[name]
