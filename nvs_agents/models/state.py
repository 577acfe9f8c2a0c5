"""StatePolicy: language-conditioned behaviour cloning from privileged state, no cameras.

The learnability ceiling of the desk's demonstrations and a baseline for users without
cameras. Per step it reads robot_obs and scene_obs (every Euler angle as its sine and
cosine, so that a yaw near +-pi is one region, not two), optionally the previous action, how
far the hand trails the actions sent since the instruction (see :func:`command_lag`), how far
each block moved and turned since then (see :func:`block_progress`) and the time since the
instruction, and the instruction's embedding; an MLP predicts the next
``chunk`` actions (by default with the image models' logistic-mixture head, whose mode
commits to one of the expert's behaviours where an L1 regression averages "wait" and "move
fast" into a creep), and acting averages the predictions that earlier steps made for the
current one (ACT's temporal ensembling).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from nvs_agents.models.base import PolicyModel, check_idle_action
from nvs_agents.models.heads import (
    ARM_DIMS, ENSEMBLE_DECAY, ActionHead, MixtureConfig, chunk_actions, ensemble_chunks, masked_mean,
)
from nvs_envs import EP_LEN
from nvs_envs.control import ControlConfig
from nvs_envs.rotations import wrap_angle
from nvs_envs.state import ROBOT_OBS_DIM, SCENE_OBS_DIM, TCP_EULER, TCP_POS

BLOCK_EULERS = tuple(slice(9 + 6 * i, 12 + 6 * i) for i in range(3))  # scene_obs: each block's Euler xyz


def block_positions(scene: torch.Tensor) -> torch.Tensor:
    """(..., 24) scene_obs -> (..., 9) the three blocks' positions."""
    return torch.cat([scene[..., s.start - 3:s.start] for s in BLOCK_EULERS], dim=-1)


def block_yaws(scene: torch.Tensor) -> torch.Tensor:
    """(..., 24) scene_obs -> (..., 3) the three blocks' yaws (Euler z)."""
    return torch.cat([scene[..., s.stop - 1:s.stop] for s in BLOCK_EULERS], dim=-1)


def state_features(robot_obs: np.ndarray | torch.Tensor, scene_obs: np.ndarray | torch.Tensor) -> torch.Tensor:
    """(..., 15) robot_obs and (..., 24) scene_obs -> (..., 51) features, angles as (sin, cos)."""
    robot = torch.as_tensor(robot_obs, dtype=torch.float32)
    scene = torch.as_tensor(scene_obs, dtype=torch.float32)
    angle_slices = [robot[..., TCP_EULER], *(scene[..., s] for s in BLOCK_EULERS)]
    angles = torch.cat(angle_slices, dim=-1)
    keep_robot = torch.cat([robot[..., :TCP_EULER.start], robot[..., TCP_EULER.stop:]], dim=-1)
    keep_scene = scene[..., :BLOCK_EULERS[0].start - 3]  # the joints and lights before the block poses
    return torch.cat([keep_robot, keep_scene, block_positions(scene), torch.sin(angles), torch.cos(angles)], dim=-1)


STATE_FEATURES = ROBOT_OBS_DIM + SCENE_OBS_DIM + 12  # 12 angles gain a second (sin, cos) entry
BLOCK_FEATURES = 3 * 5  # per block: its offset from the TCP and the (sin, cos) of its yaw relative to the TCP's


def block_features(robot_obs: np.ndarray | torch.Tensor, scene_obs: np.ndarray | torch.Tensor) -> torch.Tensor:
    """(..., 15) features of where each block is from the hand: its position minus the TCP's and the
    sine and cosine of its yaw minus the TCP's (a grasp is placed by these, not by absolute poses)."""
    robot = torch.as_tensor(robot_obs, dtype=torch.float32)
    scene = torch.as_tensor(scene_obs, dtype=torch.float32)
    tcp, tcp_yaw = robot[..., TCP_POS], robot[..., TCP_EULER.stop - 1:TCP_EULER.stop]
    offsets = block_positions(scene) - tcp.tile(3)
    yaws = block_yaws(scene) - tcp_yaw
    return torch.cat([offsets, torch.sin(yaws), torch.cos(yaws)], dim=-1)


def block_progress(scene_obs: np.ndarray | torch.Tensor, start_scene: np.ndarray | torch.Tensor) -> torch.Tensor:
    """(..., 15) features of how far each block moved and turned since the instruction: its position
    minus its position then and the sine and cosine of its yaw's change (a push or a rotation
    succeeds by these, which the scene now does not show)."""
    scene = torch.as_tensor(scene_obs, dtype=torch.float32)
    start = torch.as_tensor(start_scene, dtype=torch.float32)
    moved, turned = block_positions(scene) - block_positions(start), block_yaws(scene) - block_yaws(start)
    return torch.cat([moved, torch.sin(turned), torch.cos(turned)], dim=-1)


HEADS = ("l1", "mixture")
_LAYER_MODULES = 4  # Linear, LayerNorm, GELU, Dropout per hidden layer of StatePolicy.mlp
MIXTURE_WIDTH = 128  # features per chunk step fed to the mixture head
_STEPS = np.array([ControlConfig.pos_step] * 3 + [ControlConfig.rot_step] * 3, np.float32)


def target_pose(robot_obs: torch.Tensor, lag: torch.Tensor) -> torch.Tensor:
    """robot_obs with the TCP's pose moved to the controller's target: the pose plus the command
    lag (:func:`command_lag`), where the actions sent so far take the hand."""
    robot = torch.as_tensor(robot_obs, dtype=torch.float32)
    lead = torch.as_tensor(lag, dtype=torch.float32) * torch.from_numpy(_STEPS)
    return torch.cat([robot[..., :6] + lead, robot[..., 6:]], dim=-1)


def command_lag(commanded: np.ndarray, pose: np.ndarray, start_pose: np.ndarray) -> np.ndarray:
    """How far the hand trails what was commanded since the instruction, in action units (..., 6).

    ``commanded`` sums the relative actions sent since the instruction; ``pose`` and
    ``start_pose`` are the TCP position + Euler angles now and when it came. The env adds each
    action to a persistent target pose that the hand reaches steps later, so this lag (the
    target's lead, up to its lead at the start) is state that robot_obs does not show."""
    moved = np.asarray(pose, np.float32) - np.asarray(start_pose, np.float32)
    moved[..., 3:] = wrap_angle(moved[..., 3:])
    return (np.asarray(commanded, np.float32) - moved / _STEPS).astype(np.float32)


@dataclass(frozen=True)
class StatePolicyConfig:
    """Inputs, MLP and action chunk of StatePolicy."""

    lang_dim: int = 384
    hidden: int = 512
    layers: int = 3
    dropout: float = 0.1
    chunk: int = 10  # future actions predicted per step
    label: str = "clean"  # train on the expert's clean actions ("clean", DART) or the executed ones
    resample_phrasing: bool = True  # each sample's instruction drawn from all its task's training paraphrases
    ensemble_decay: float = ENSEMBLE_DECAY  # temporal ensembling weight exp(-decay * age) of older predictions
    previous_action: bool = False  # read the action sent at the previous step (on, the policy copies it)
    command_lag: bool = True  # read how far the hand trails the actions sent since the instruction
    relative_blocks: bool = False  # also read each block's offset and yaw from the hand (see block_features)
    # ... from the controller's target pose (the hand plus its command lag) instead: the pose the actions move
    blocks_from_target: bool = False
    block_progress: bool = False  # also read how far each block moved and turned since the instruction
    time_input: bool = True  # read the steps since the instruction (as a fraction of EP_LEN)
    gripper_weight: float = 0.1  # of the gripper's logistic loss against the arm's L1 (the l1 head)
    head: str = "mixture"  # "mixture": the logistic-mixture head of the image models (its mode); "l1": L1 regression
    film: bool = False  # also scale and shift each hidden layer's features by the instruction (FiLM)
    # the share of training samples whose command lag is zeroed, so that the policy also learns to start a
    # motion from rest instead of only carrying on the one the lag shows (ChauffeurNet's past-motion dropout)
    lag_dropout: float = 0.0
    drop_idle: bool = False  # train on no step where the expert idles (arm still, gripper unchanged): see idle_steps
    idle_action: float = 0.0  # the largest clean arm action that counts as idle (0: only the expert's holds)

    def __post_init__(self) -> None:
        if not 0.0 <= self.lag_dropout <= 1.0:
            raise ValueError(f"lag_dropout must be in [0, 1], got {self.lag_dropout}")
        check_idle_action(self.idle_action)
        if self.blocks_from_target and not self.relative_blocks:
            raise ValueError("blocks_from_target places the relative_blocks features: set relative_blocks=true too")

    @property
    def window(self) -> int:  # the trainer's window: one step and its chunk of targets
        return self.chunk


class StatePolicy(PolicyModel):
    """Language-conditioned BC on state (see the module docstring)."""

    name: ClassVar[str] = "state"
    version: ClassVar[int] = 1
    config_class: ClassVar[type] = StatePolicyConfig
    uses_state = True

    def __init__(self, config: StatePolicyConfig = StatePolicyConfig()) -> None:
        super().__init__(config)
        c = config
        self.in_dim = (STATE_FEATURES + BLOCK_FEATURES * (c.relative_blocks + c.block_progress)
                       + 7 * c.previous_action + 6 * c.command_lag + c.time_input)
        self.register_buffer("feat_mean", torch.zeros(self.in_dim))
        self.register_buffer("feat_std", torch.ones(self.in_dim))
        layers: list[nn.Module] = []
        width = self.in_dim + c.lang_dim
        for _ in range(c.layers):
            layers += [nn.Linear(width, c.hidden), nn.LayerNorm(c.hidden), nn.GELU(), nn.Dropout(c.dropout)]
            width = c.hidden
        self.mlp = nn.Sequential(*layers)
        if c.film:  # zero-initialised: training starts from the concatenating MLP
            self.film = nn.ModuleList(nn.Linear(c.lang_dim, 2 * c.hidden) for _ in range(c.layers))
            for f in self.film:
                nn.init.zeros_(f.weight)
                nn.init.zeros_(f.bias)
        if c.head not in HEADS:
            raise ValueError(f"unknown head {c.head!r}; valid: {', '.join(HEADS)}")
        if c.head == "l1":
            self.arm = nn.Linear(width, c.chunk * ARM_DIMS)
            self.gripper = nn.Linear(width, c.chunk)
        else:
            self.per_step = nn.Linear(width, c.chunk * MIXTURE_WIDTH)
            self.mixture = ActionHead(MIXTURE_WIDTH, MixtureConfig())

    @property
    def context(self) -> int:
        return 1

    def frame_keys(self) -> tuple[str, ...]:
        return ()

    def inference_keys(self) -> tuple[str, ...]:
        return ("robot_obs", "scene_obs")

    def image_sizes(self) -> dict[str, int]:
        return {}

    def inputs(self, frame: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """(B, in_dim) unnormalised inputs from a frame's ``robot_obs``, ``scene_obs`` and the step
        inputs that the config reads (:meth:`step_input_keys`)."""
        c, robot_obs, scene_obs = self.config, frame["robot_obs"], frame["scene_obs"]
        parts = [state_features(robot_obs, scene_obs)]
        if c.relative_blocks:
            parts.append(block_features(target_pose(robot_obs, frame["lag"]) if c.blocks_from_target else robot_obs,
                                        scene_obs))
        if c.block_progress:
            parts.append(block_progress(scene_obs, frame["start_scene"]))
        if c.previous_action:
            parts.append(frame["prev_action"].float())
        if c.command_lag:
            parts.append(frame["lag"].float())
        if c.time_input:
            parts.append(frame["t"].float()[..., None] / EP_LEN)
        return torch.cat(parts, dim=-1)

    def set_normalisation(self, inputs: torch.Tensor) -> None:
        """Fit the input normalisation to training inputs (B, in_dim); it travels in the checkpoint."""
        self.feat_mean.copy_(inputs.mean(0))
        self.feat_std.copy_(inputs.std(0).clamp(min=1e-2))  # a nearly constant input (the button) stays small

    def _hidden(self, inputs: torch.Tensor, lang: torch.Tensor) -> torch.Tensor:
        h = torch.cat([(inputs - self.feat_mean) / self.feat_std, lang], dim=-1)
        if not self.config.film:
            return self.mlp(h)
        for i, layer in enumerate(self.mlp):
            h = layer(h)
            if i % _LAYER_MODULES == 1:  # after each LayerNorm: the instruction gates which features pass
                scale, shift = self.film[i // _LAYER_MODULES](lang).chunk(2, dim=-1)
                h = h * (1.0 + scale) + shift
        return h

    def _predict(self, inputs: torch.Tensor, lang: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The L1 head's (B, chunk, 6) arm actions and (B, chunk) gripper logits."""
        h = self._hidden(inputs, lang)
        return self.arm(h).reshape(-1, self.config.chunk, ARM_DIMS), self.gripper(h)

    def mixture_params(self, inputs: torch.Tensor, lang: torch.Tensor) -> dict[str, torch.Tensor]:
        """The mixture head's parameters per chunk step (B, chunk, ...)."""
        h = self.per_step(self._hidden(inputs, lang)).reshape(-1, self.config.chunk, MIXTURE_WIDTH)
        return self.mixture(h)

    def predict_chunk(self, inputs: torch.Tensor, lang: torch.Tensor) -> torch.Tensor:
        """(B, chunk, 7): the arm actions and the gripper as P(open)."""
        if self.config.head == "l1":
            arm, grip = self._predict(inputs, lang)
            return torch.cat([arm, torch.sigmoid(grip)[..., None]], dim=-1)
        return chunk_actions(self.mixture_params(inputs, lang))

    def loss(self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
             ) -> dict[str, torch.Tensor]:
        """A :class:`~nvs_agents.training.state_data.StateDataset` batch: raw inputs, ``lang`` (B, 384),
        ``actions`` (B, chunk, 7) labels and their ``mask`` (B, chunk)."""
        lag = batch["lag"]
        if self.config.lag_dropout > 0:
            lag = lag * (torch.rand(len(lag), 1, generator=generator, device=lag.device) >= self.config.lag_dropout)
        inputs = self.inputs({**batch, "lag": lag})
        target, mask = batch["actions"], batch["mask"].float()
        if self.config.head == "mixture":
            arm_nll, grip_ce = self.mixture.nll(self.mixture_params(inputs, batch["lang"]), target)
            arm, grip = masked_mean(arm_nll, batch["mask"]), masked_mean(grip_ce, batch["mask"])
            return {"arm_nll": arm, "gripper": grip, "loss": arm + grip}
        arm, grip = self._predict(inputs, batch["lang"])
        arm_l1 = (F.l1_loss(arm, target[..., :ARM_DIMS], reduction="none").sum(-1) * mask).sum() / mask.sum()
        open_ = (target[..., ARM_DIMS] > 0).float()
        grip_ce = (F.binary_cross_entropy_with_logits(grip, open_, reduction="none") * mask).sum() / mask.sum()
        return {"arm_l1": arm_l1, "gripper": grip_ce, "loss": arm_l1 + self.config.gripper_weight * grip_ce}

    def step_input_keys(self) -> tuple[str, ...]:
        # the agent tracks them since the instruction (robot_obs and scene_obs: inference keys)
        return ("prev_action", "lag", "t") + ("start_scene",) * self.config.block_progress

    def step_features(self, frame: dict[str, torch.Tensor]) -> torch.Tensor:
        """(B, in_dim) unnormalised inputs of one step's state and step inputs."""
        return self.inputs(frame)

    def act(self, history: torch.Tensor, lang: torch.Tensor, memory: dict[str, Any]) -> torch.Tensor:
        """The ensembled action for the latest step; ``memory`` keeps the chunks predicted so far
        (cleared with each instruction)."""
        return self.act_batch(history, lang, [memory])[0]

    def act_batch(self, history: torch.Tensor, lang: torch.Tensor, memories: list[dict[str, Any]]) -> torch.Tensor:
        """:meth:`act` for several envs: one forward pass, each env's chunks ensembled on its own."""
        predicted = self.predict_chunk(history[:, -1], lang)  # (B, chunk, 7): gripper as P(open)
        return torch.stack([ensemble_chunks(m, chunk, self.config.ensemble_decay)
                            for m, chunk in zip(memories, predicted)])
