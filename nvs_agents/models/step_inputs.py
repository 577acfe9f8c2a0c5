"""What an image policy knows per step besides its cameras, as one normalised vector.

The expert's actions depend on state the images show poorly or not at all: the robot's own
pose and gripper (robot_obs, the TCP's Euler angles as sine and cosine), the action sent at the
step before, how far the hand trails the actions sent since the instruction (the env adds each
action to a persistent target pose, :func:`~nvs_agents.models.state.command_lag`) and the steps
since the instruction. Training windows carry these per frame (``WindowDataset.step_inputs``),
the agent tracks them per env, and :class:`StepInputs` turns the chosen ones into features
normalised by statistics fitted once to the training data (they travel in the checkpoint).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from nvs_agents.models.base import LABELS, check_idle_action
from nvs_envs import EP_LEN
from nvs_envs.state import ROBOT_OBS_DIM, TCP_EULER

ROBOT_FEATURES = ROBOT_OBS_DIM + 3  # the TCP's three angles become (sin, cos) pairs


def robot_features(robot_obs: torch.Tensor) -> torch.Tensor:
    """(..., 15) robot_obs -> (..., 18): the TCP's Euler angles as their sines and cosines."""
    angles = robot_obs[..., TCP_EULER]
    rest = torch.cat([robot_obs[..., :TCP_EULER.start], robot_obs[..., TCP_EULER.stop:]], dim=-1)
    return torch.cat([rest, torch.sin(angles), torch.cos(angles)], dim=-1)


class StepInputs(nn.Module):
    """The chosen step inputs of a frame (keys ``robot_obs``, ``prev_action``, ``lag``, ``t``) ->
    (..., dim) normalised features (``dim`` 0, and nothing to call, when none is chosen)."""

    def __init__(self, proprioception: bool, previous_action: bool, command_lag: bool, time_input: bool) -> None:
        super().__init__()
        chosen = {"robot_obs": proprioception, "prev_action": previous_action, "lag": command_lag, "t": time_input}
        self.keys = tuple(k for k, on in chosen.items() if on)
        widths = {"robot_obs": ROBOT_FEATURES, "prev_action": 7, "lag": 6, "t": 1}
        self.dim = sum(widths[k] for k in self.keys)
        self.register_buffer("mean", torch.zeros(self.dim))
        self.register_buffer("std", torch.ones(self.dim))

    def raw(self, frame: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The unnormalised features of ``frame``'s step inputs."""
        parts = []
        for key in self.keys:
            value = torch.as_tensor(frame[key], device=self.mean.device)
            if key == "robot_obs":
                parts.append(robot_features(value.float()))
            elif key == "t":
                parts.append(value.float()[..., None] / EP_LEN)
            else:
                parts.append(value.float())
        if not parts:
            raise ValueError("no step inputs are chosen")
        return torch.cat(parts, dim=-1)

    def forward(self, frame: Mapping[str, torch.Tensor]) -> torch.Tensor:
        return (self.raw(frame) - self.mean) / self.std

    def fit(self, inputs: Mapping[str, np.ndarray]) -> None:
        """Fit the normalisation to the step inputs of the training frames (each (N, ...))."""
        if not self.dim:
            return
        raw = self.raw({k: torch.from_numpy(np.asarray(v)) for k, v in inputs.items()})
        self.mean.copy_(raw.mean(0))
        self.std.copy_(raw.std(0).clamp(min=1e-2))  # a nearly constant input stays small


@dataclass(frozen=True)
class StepInputFields:
    """The config switches every image policy shares: which step inputs it reads, the actions it
    imitates (``clean``: the expert's of a DART collection, or ``executed``), whether each
    window's instruction is drawn from all of its task's training paraphrases and whether the
    expert's idle steps count as labels."""

    proprioception: bool = True  # robot_obs, the TCP's angles as (sin, cos)
    # the two below are off by default: over a window of frames a policy reading them copies its own
    # previous action and, from a standing start, never moves (docs/learning.md)
    previous_action: bool = False  # the action sent at the step before (zeros at an instruction's first)
    command_lag: bool = False  # how far the hand trails the actions sent since the instruction
    time_input: bool = True  # steps since the instruction, / EP_LEN
    label: str = "clean"
    resample_phrasing: bool = True
    drop_idle: bool = False  # no action loss where the expert idles (nvs_agents.training.data.idle_steps)
    idle_action: float = 0.0  # the largest clean arm action that counts as idle (0: only the expert's holds)

    def __post_init__(self) -> None:
        if self.label not in LABELS:
            raise ValueError(f"unknown label {self.label!r}; valid: {', '.join(LABELS)}")
        check_idle_action(self.idle_action)

    def step_inputs(self) -> StepInputs:
        """The module of the chosen step inputs."""
        return StepInputs(self.proprioception, self.previous_action, self.command_lag, self.time_input)
