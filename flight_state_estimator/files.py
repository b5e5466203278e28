"""Small file-system helpers shared by the writers (bags, reports): no partial or lost outputs."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ['replace_into']


def replace_into(staged: Path, target: Path, aside: Path) -> None:
    """Rename the complete ``staged`` file or folder onto ``target``.

    An existing target is first moved to ``aside`` (in the same staging folder, removed by the caller)
    and moved back if the final rename fails, so the old output is never lost half-way.
    """
    if not (target.exists() or target.is_symlink()):
        os.rename(staged, target)
        return
    os.rename(target, aside)
    try:
        os.rename(staged, target)
    except BaseException:
        os.rename(aside, target)
        raise
