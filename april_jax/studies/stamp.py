"""Where a study's results came from: the commit, the package versions, the devices.

Every study that ``april reproduce`` runs writes ``OUT/stamp.json`` beside its
``results.csv``; ``tools/claims.py`` reads the commit back into the generated
tables (docs/tables.md). The stamp is JSON, written atomically.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
from collections.abc import Mapping
from importlib import metadata
from typing import Any

from april_jax._io import write_text_atomic

__all__ = ["PACKAGES", "commit", "read", "write"]

PACKAGES = ("april-jax", "jax", "jaxlib", "numpy", "chex", "optax", "brax", "mujoco", "mujoco-mjx")
"""The distributions whose versions a stamp records (absent ones are left out)."""


def _git(args: list[str], where: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", where, *args], capture_output=True, text=True,
                             timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def commit() -> dict[str, Any]:
    """The commit of the code that runs: ``{"commit": SHA or None, "dirty": bool or None}``.

    Read from the git checkout that holds this package (an editable install
    or a clone on ``sys.path``), else from the current folder's checkout; a
    package installed from a wheel outside any checkout has no commit
    (``None``). ``dirty`` is True when tracked files differ from the commit.
    """
    here = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    for where in (here, os.getcwd()):
        sha = _git(["rev-parse", "HEAD"], where)
        if sha:
            status = _git(["status", "--porcelain", "--untracked-files=no"], where)
            return {"commit": sha, "dirty": None if status is None else bool(status)}
    return {"commit": None, "dirty": None}


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def write(out: str, study: str, settings: Mapping[str, Any], seconds: float) -> str:
    """Write ``OUT/stamp.json`` for ``study`` run with ``settings``; return its path.

    Args:
      out: the study's results folder.
      study: its name (``fig2``, ``swarm``, ...).
      settings: what it ran (runs, queries, seed, ...), JSON-serialisable.
      seconds: its wall time.

    Returns:
      The path written.
    """
    import jax

    stamp = {"study": study, **commit(), "versions": _versions(),
             "devices": jax.device_count(), "platform": jax.devices()[0].platform,
             "cpus": os.cpu_count(), "machine": platform.machine(),
             "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
             "seconds": round(float(seconds), 1), "settings": dict(settings)}
    path = os.path.join(out, "stamp.json")
    write_text_atomic(path, json.dumps(stamp, indent=1, sort_keys=True) + "\n")
    return path


def read(folder: str) -> dict[str, Any] | None:
    """The stamp of a results folder (``FOLDER/stamp.json``), or None if it has none."""
    path = os.path.join(folder, "stamp.json")
    if not os.path.isfile(path):
        return None
    with open(path, encoding="utf-8") as f:
        return json.load(f)
