"""The fleet's optional libraries (Dask, distributed, pyarrow): imported when a batch needs them.

They are the ``fleet`` extra (``pip install .[fleet]``); a single-flight user has none of them, so
nothing imports them at module level, and a missing one is a one-line ``FseError`` saying how to
install it.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from ..errors import FseError

__all__ = ['INSTALL_HINT', 'require']

INSTALL_HINT = ('pip install ".[fleet]" in the package source (or: pip install dask distributed pyarrow); '
                'estimating one flight at a time needs none of it')


def require(module: str) -> ModuleType:
    """Import one of the fleet's optional modules; FseError saying how to install it when missing."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise FseError(f'many flights run on Dask and write a Parquet table, and {err.name or module} is not '
                       f'installed: {INSTALL_HINT}') from err
