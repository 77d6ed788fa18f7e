"""Lazy exports: a package lists its public names and loads their modules on first use.

``import embodied_algos`` (or one of its subpackages) then imports neither torch nor a trainer; the
first ``embodied_algos.ResidualSAC`` does. A package sets ``__getattr__, __dir__ =
lazy_exports(__name__, EXPORTS, globals())``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_exports(
    package: str, exports: dict[str, str], namespace: dict[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module ``__getattr__`` and ``__dir__`` of ``package`` for ``exports``.

    Args:
        package: the package's ``__name__``.
        exports: public name -> module that defines it; a name without a dot is a submodule of
            ``package`` (``"config"``), one with dots a full module path (``"embodied_algos.api"``).
        namespace: the package's ``globals()``: a loaded name is stored there, so later look-ups
            no longer reach ``__getattr__``.
    """

    def __getattr__(name: str) -> Any:
        if name in exports:
            module = exports[name] if "." in exports[name] else f"{package}.{exports[name]}"
            value = getattr(importlib.import_module(module), name)
            namespace[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(namespace.get("__all__", ())))

    return __getattr__, __dir__
