"""Checkpoints shipped with the package, run by ``nvs-eval --agent pretrained:NAME``.

Each is named under the entry-point group ``nvs_desk.pretrained`` (pyproject.toml); how each
was trained and what it scores is in docs/learning.md.
"""

from __future__ import annotations

from importlib import resources

STATE = resources.files(__name__) / "state_D.pt"  # StatePolicy, trained on scene D
NVSPOLICY = resources.files(__name__) / "nvspolicy_D.pt"  # NVSPolicy, 30,000 policy steps on D_84n
