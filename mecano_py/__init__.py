"""mecano_py: flexible-multibody analysis with geometrically exact beams.

Scripts use ``mecano_py.run(deck)``, ``mecano_py.load_deck``, ``mecano_py.build_model``,
``mecano_py.solve`` and ``mecano_py.open_result`` (see :mod:`mecano_py.api`); they are
imported on first use so that ``import mecano_py`` stays cheap.
"""

from __future__ import annotations

__version__ = "0.1.0"

_API = {"run": "mecano_py.api", "solve": "mecano_py.api", "load_deck": "mecano_py.api",
        "loads_deck": "mecano_py.api", "build_model": "mecano_py.api",
        "open_result": "mecano_py.output"}

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    if name in _API:
        import importlib

        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'mecano_py' has no attribute {name!r}")
