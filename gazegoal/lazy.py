"""Public names a package imports from its modules only when first used (PEP 562), so that a flag,
a config or a page loads the module it needs and not torch or the simulator.

    >>> getattr_, dir_ = lazy_exports("gazegoal.segmentation", {"SegmenterConfig": "segment"})
    >>> getattr_("SegmenterConfig").__name__, "SegmenterConfig" in dir_()
    ('SegmenterConfig', True)
"""

from __future__ import annotations

import sys
from importlib import import_module


def lazy_exports(package: str, exports: dict[str, str]):
    """A package's ``__getattr__`` and ``__dir__``: ``exports`` maps each public name to the
    package's module (relative to it) that defines it."""
    def __getattr__(name: str):
        if name in exports:
            return getattr(import_module(f".{exports[name]}", package), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *exports})

    return __getattr__, __dir__
