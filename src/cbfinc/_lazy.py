"""Names of a package imported on first access (PEP 562), for the packages whose ``__init__``
should not import every module of the layer (``cbfinc.geometry``, ``cbfinc.control``)."""

from __future__ import annotations

from collections.abc import Callable
from importlib import import_module
from typing import Any


def lazy_attributes(package: str, names: dict[str, str], namespace: dict[str, Any]
                    ) -> Callable[[str], Any]:
    """The module ``__getattr__`` of ``package``: a name of ``names`` (public name -> the
    package's module that defines it) is imported on its first access and kept in
    ``namespace`` (the package's ``globals()``), so that later lookups skip the hook; any
    other name raises AttributeError, as a module without the hook would."""

    def module_getattr(name: str) -> Any:
        module = names.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(f"{package}.{module}"), name)
        namespace[name] = value
        return value

    return module_getattr
