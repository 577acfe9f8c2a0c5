"""The versions that made a result: stored in results.json, datasets and checkpoints.

The physics (mujoco) decides every figure the project reports, so a result carries the
versions of the packages that produced it and the project's own version and git revision;
the mujoco version is also part of an evaluation's and a dataset's identity, so a run made
with one version is not resumed with another.
"""

from __future__ import annotations

import platform
import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

PACKAGES = ("mujoco", "numpy", "gymnasium")  # always reported


def package_version(package: str) -> str | None:
    """The installed version of ``package``, or None."""
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


@lru_cache(maxsize=1)
def git_revision() -> str | None:
    """The commit of the checkout this package runs from (``<sha>-dirty`` with local edits), or
    None (an installed wheel, or no git)."""
    root = Path(__file__).resolve().parent.parent
    try:
        top = subprocess.run(["git", "-C", str(root), "rev-parse", "--show-toplevel"], capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
        if Path(top).resolve() != root:  # site-packages inside some other repository
            return None
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{sha}-dirty" if dirty else sha or None


def versions(*extra: str) -> dict[str, Any]:
    """Package versions (mujoco, numpy, gymnasium and the ``extra`` ones, e.g. torch where a
    model ran), the project's own version and its git revision."""
    from nvs_envs import __version__

    out: dict[str, Any] = {"nvs_desk": __version__, "git": git_revision(), "python": platform.python_version()}
    out.update({p: package_version(p) for p in (*PACKAGES, *extra)})
    return out


def differing(records: dict[str, dict[str, Any] | None], package: str = "mujoco") -> dict[str, str]:
    """``{name: version}`` of ``package`` per record where the records do not all agree, else {}.

    A record without versions counts as ``unknown``."""
    found = {name: str((v or {}).get(package) or "unknown") for name, v in records.items()}
    return found if len(set(found.values())) > 1 else {}
