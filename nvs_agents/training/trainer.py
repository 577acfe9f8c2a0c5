"""Training runs: presets, the staged loop, checkpoints, loss curves, resume.

A run trains in stages: NVSPolicy with the disentangled encoder first trains the
cycle-consistent VAE on rendered view pairs (stage ``vae``), then encodes every frame once with
the frozen encoder, reading the images from the dataset a chunk at a time (the posteriors are
cached in ``<out>/latents`` for a resume, or an ablation started from the same VAE, to reuse),
and trains the policy and student on them (stage ``policy``); every other model has the
``policy`` stage only, encoders trained end to end.
AdamW throughout. One file, ``<out>/checkpoint.pt``, holds everything (see checkpoint.py) and
is rewritten every ``ckpt_every`` steps and at the end of each stage, together with
``loss.csv`` and ``loss.png``. With a preset's ``ema`` the file holds the exponential moving
average of each stage's weights (what an agent loads; the raw weights travel in the train
state), which measured better than the last weights (docs/learning.md).
``resume=True`` continues a run from that file, with the model,
optimizer and all random streams restored, so an interrupted run ends where an uninterrupted
one would (on CPU, where torch is deterministic; all draws come from the seed). Raising a
preset's step counts and resuming extends a finished run.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import os
import tempfile
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from nvs_agents.models import VARIANTS, PolicyModel, make_model
from nvs_agents.training.checkpoint import build_model, load_checkpoint, save_checkpoint, slim_checkpoint
from nvs_agents.training.data import Stats, Store, WindowDataset, open_store, to_torch
from nvs_agents.training.distributed import Distributed, from_env
from nvs_agents.training.pairs import collect_view_pairs, distorted_batch
from nvs_agents.training.state_data import StateDataset
from nvs_envs.data.collector import NOVEL_BACKEND

CHECKPOINT = "checkpoint.pt"
SNAPSHOTS = "snapshots"  # the run folder's agents of earlier steps (Preset.snapshot_every)
LATENTS = "latents"  # the run folder's cache of encoded posteriors


@dataclass(frozen=True)
class Preset:
    """Budget of a run: step counts, batch sizes, learning rates, logging and checkpoint periods."""

    name: str
    steps: int  # policy stage
    batch_size: int  # windows per batch for models on cached VAE latents
    image_batch_size: int  # windows per batch for models that encode images end to end (costlier per window)
    state_batch_size: int  # samples per batch for the state policy (one step each, cheap)
    vae_steps: int
    vae_batch: int
    n_pairs: int
    lr: float = 3e-4
    vae_lr: float = 1e-4  # Jha et al.
    weight_decay: float = 1e-2
    grad_clip: float = 1.0
    log_every: int = 50
    ckpt_every: int = 1000
    ema: float = 0.0  # decay per step of the weights' moving average that checkpoints hold (0: the raw weights);
    # it warms up as (1 + step) / (10 + step) until it reaches this
    snapshot_every: int = 0  # also keep <out>/snapshots/<stage>_<step>.pt every this many steps (0: none)
    lr_schedule: str = "constant"  # each stage's learning rate over its steps: "constant" or "cosine" (to 0)

    def __post_init__(self) -> None:
        sizes = (self.steps, self.batch_size, self.image_batch_size, self.state_batch_size, self.vae_batch,
                 self.log_every, self.ckpt_every)
        if min(sizes) < 1 or self.vae_steps < 0 or self.snapshot_every < 0 or not 0 <= self.ema < 1:
            raise ValueError(f"invalid preset {self}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"unknown lr_schedule {self.lr_schedule!r}; valid: {', '.join(LR_SCHEDULES)}")

    def lr_at(self, lr: float, step: int, steps: int) -> float:
        """A stage's learning rate at ``step`` of its ``steps``: ``lr`` throughout, or its half cosine
        from ``lr`` to 0 (the raw weights settle instead of staying as noisy as at the start)."""
        if self.lr_schedule == "constant":
            return lr
        return 0.5 * lr * (1.0 + math.cos(math.pi * min(step, steps) / steps))


LR_SCHEDULES = ("constant", "cosine")


PRESETS: dict[str, Preset] = {
    # about a minute on one CPU core: checks the whole pipeline, learns little
    "smoke": Preset("smoke", steps=40, batch_size=4, image_batch_size=2, state_batch_size=16, vae_steps=20,
                    vae_batch=8, n_pairs=32, lr=1e-3, vae_lr=1e-3, log_every=2, ckpt_every=20),
    # at most about two hours on 2 CPU cores per model (measured in the report)
    "cpu": Preset("cpu", steps=6000, batch_size=32, image_batch_size=8, state_batch_size=256, vae_steps=1500,
                  vae_batch=16, n_pairs=3000, lr=3e-4, vae_lr=3e-4, log_every=50, ckpt_every=500, ema=0.999),
    # the paper's scale, for a GPU
    "full": Preset("full", steps=200_000, batch_size=64, image_batch_size=32, state_batch_size=1024,
                   vae_steps=50_000, vae_batch=64, n_pairs=40_000, lr=1e-4, log_every=200, ckpt_every=5000,
                   ema=0.999),
}


def get_preset(name: str, **overrides: Any) -> Preset:
    """A preset of :data:`PRESETS`, with field overrides (e.g. ``steps=10``)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; valid: {', '.join(PRESETS)}")
    return dataclasses.replace(PRESETS[name], **overrides)


def resolve_device(device: str | None = None) -> torch.device:
    """CUDA when present (never required), else CPU; an explicit name wins."""
    return torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))


def write_curves(history: list[dict[str, Any]], out: Path) -> None:
    """``loss.csv`` (one row per logged step) and ``loss.png`` (one panel per stage) under ``out``."""
    if not history:
        return
    columns = ["stage", "step", *sorted({k for row in history for k in row} - {"stage", "step"})]
    with open(out / "loss.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, columns)
        writer.writeheader()
        writer.writerows(history)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stages = list(dict.fromkeys(row["stage"] for row in history))
    fig, axes = plt.subplots(1, len(stages), figsize=(5.5 * len(stages), 3.8), squeeze=False)
    for ax, stage in zip(axes[0], stages):
        rows = [r for r in history if r["stage"] == stage]
        steps = [r["step"] for r in rows]
        for key in sorted({k for r in rows for k in r} - {"stage", "step", "lr"}):  # loss.csv has the lr
            ax.plot(steps, [r.get(key, np.nan) for r in rows], label=key, lw=2 if key == "loss" else 1)
        ax.set_title(f"stage {stage}")
        ax.set_xlabel("step")
        ax.set_yscale("symlog")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "loss.png", dpi=90)
    plt.close(fig)


class _Run:
    """State of one training run (internal to :func:`train`)."""

    def __init__(self, model: PolicyModel, variant: str, preset: Preset, seed: int, out: Path, stats: Stats,
                 device: torch.device, metadata: dict[str, Any], train_state: dict[str, Any] | None,
                 progress: bool, dist: Distributed) -> None:
        self.model, self.variant, self.preset, self.seed, self.out = model, variant, preset, seed, out
        self.stats, self.device, self.metadata, self.dist = stats, device, metadata, dist
        self.progress = progress
        self.rng = np.random.default_rng(seed)  # the data stream: the same in every process
        self.gen = torch.Generator(device=device).manual_seed(dist.seed(seed))  # the model's noise: its own
        if not dist.main and not train_state:
            torch.manual_seed(dist.seed(seed))  # dropout: its own (the weights were made from the shared seed)
        self.state: dict[str, Any] = {"steps": {}, "history": [], "optimizer": None, "seed": seed}
        if train_state:
            if "rng" not in train_state:
                raise ValueError(f"{out / CHECKPOINT} was slimmed for shipping (no optimizer or random state) and "
                                 "cannot resume; start a new run")
            ranks = train_state.get("ranks", [train_state["rng"]])
            if len(ranks) != dist.world:
                raise ValueError(f"{out / CHECKPOINT} trained in {len(ranks)} process(es); resume it with as many "
                                 f"(torchrun --nproc-per-node {len(ranks)}), not {dist.world}")
            self.state = train_state
            self.rng.bit_generator.state = train_state["rng"]["numpy"]
            torch.set_rng_state(ranks[dist.rank]["torch"])
            self.gen.set_state(ranks[dist.rank]["generator"])
        self.ema: dict[str, torch.Tensor] | None = None
        if preset.ema > 0:  # averaged from the checkpoint's weights on
            self.ema = {k: v.detach().clone() for k, v in model.state_dict().items() if v.is_floating_point()}
        raw = self.state.pop("raw_weights", None)
        if raw is not None:  # a checkpoint that holds averaged weights: training goes on from the raw ones
            model.load_state_dict(raw)

    def save(self) -> None:
        """Write the checkpoint and curves (rank 0; every process must call it, for the random states)."""
        ranks = self.dist.gather({"numpy": self.rng.bit_generator.state, "torch": torch.get_rng_state(),
                                  "generator": self.gen.get_state()})
        if not self.dist.main:
            return
        self.state["rng"] = ranks[0]
        if self.dist.world > 1:
            self.state["ranks"] = ranks
        self.state["preset"] = dataclasses.asdict(self.preset)
        weights = None
        if self.ema is not None:
            raw = {k: v.detach().cpu().clone() for k, v in self.model.state_dict().items()}
            weights = {**raw, **{k: v.cpu() for k, v in self.ema.items()}}
            self.state["raw_weights"] = raw
        save_checkpoint(self.out / CHECKPOINT, self.model, self.variant, self.stats.to_dict(), self.state,
                        self.metadata, weights=weights)
        self.state.pop("raw_weights", None)
        write_curves(self.state["history"], self.out)

    def stage(self, name: str, steps: int, module: torch.nn.Module, lr: float, draw: Callable[[], tuple[Any, ...]],
              loss: Callable[..., dict[str, torch.Tensor]]) -> None:
        """Run stage ``name`` from its saved step count up to ``steps``, training ``module``'s trainable
        weights on ``loss(*draw())`` (under torchrun: on this process's shard of each drawn batch)."""
        p = self.preset
        start = int(self.state["steps"].get(name, 0))
        if start >= steps:
            return
        if self.ema is not None and start == 0:  # each stage averages its own steps (a frozen part stays exact)
            self.ema = {k: v.detach().clone() for k, v in self.model.state_dict().items() if v.is_floating_point()}
        groups = param_groups(module)
        trained = {id(q) for g in groups for q in g}
        self._averaged = {k for k, q in self.model.named_parameters() if id(q) in trained}
        opt = torch.optim.AdamW([q for g in groups for q in g], lr=lr, weight_decay=p.weight_decay)
        saved = self.state.get("optimizer")
        if saved and saved["stage"] == name:
            opt.load_state_dict(saved["state"])
        acc: dict[str, list[float]] = defaultdict(list)
        step_loss = self.dist.wrap(_Loss(module, loss))
        self.model.train()
        bar = tqdm(range(start, steps), initial=start, total=steps, desc=f"{self.variant} {name}",
                   disable=not self.progress)
        for step in bar:
            for group in opt.param_groups:
                group["lr"] = p.lr_at(lr, step, steps)
            out = step_loss(*self.dist.shard(draw()))
            opt.zero_grad(set_to_none=True)
            out["loss"].backward()
            for group in groups:
                torch.nn.utils.clip_grad_norm_(group, p.grad_clip)
            opt.step()
            if self.ema is not None:
                self._update_ema(step)
            for k, v in out.items():
                acc[k].append(float(v.detach()))
            done = step + 1
            if done % p.log_every == 0 or done == steps:
                row = {"stage": name, "step": done, **self.dist.mean({k: float(np.mean(v)) for k, v in acc.items()}),
                       "lr": p.lr_at(lr, step, steps)}
                self.state["history"].append(row)
                bar.set_postfix(loss=f"{row['loss']:.3f}")
                acc.clear()
            snapshot = p.snapshot_every > 0 and done % p.snapshot_every == 0
            if done % p.ckpt_every == 0 or done == steps or snapshot:
                self.state["steps"][name] = done
                self.state["optimizer"] = {"stage": name, "state": opt.state_dict()}
                self.save()
                if snapshot and self.dist.main:  # an agent of this step, e.g. for a learning curve
                    slim_checkpoint(self.out / CHECKPOINT, self.out / SNAPSHOTS / f"{name}_{done:06d}.pt")


    @torch.no_grad()
    def _update_ema(self, step: int) -> None:
        """One step of the average of the stage's trained weights (the rest, frozen parts and buffers,
        are copied exactly); its decay warms up as (1 + step) / (10 + step) until it reaches the
        preset's, so that a short run's average is not dominated by its first weights."""
        d = min(self.preset.ema, (1 + step) / (10 + step))
        for k, v in self.model.state_dict().items():
            if k in self._averaged:
                self.ema[k].mul_(d).add_(v.detach(), alpha=1.0 - d)
            elif k in self.ema:
                self.ema[k].copy_(v.detach())


class _Loss(torch.nn.Module):
    """A stage's loss as a module's forward, so that DistributedDataParallel can hook its backward."""

    def __init__(self, module: torch.nn.Module, loss: Callable[..., dict[str, torch.Tensor]]) -> None:
        super().__init__()
        self.module, self.loss = module, loss

    def forward(self, *inputs: Any) -> dict[str, torch.Tensor]:
        return self.loss(*inputs)


def param_groups(module: torch.nn.Module) -> list[list[torch.nn.Parameter]]:
    """Trainable weights per top-level sub-network (and one group of the module's own).

    Gradients are clipped per group, so that one loss's scale (e.g. the student's KL) cannot
    shrink the updates of the networks it does not touch.
    """
    groups = [[q for q in child.parameters() if q.requires_grad] for child in module.children()]
    groups.append([q for q in module.parameters(recurse=False) if q.requires_grad])
    return [g for g in groups if g]


def _take_vae(model: PolicyModel, path: str | Path) -> dict[str, Any]:
    """Load the trained VAE of checkpoint ``path`` into ``model``; its VAE steps and curve rows."""
    if not model.uses_latents:
        raise ValueError(f"{model.name} with this config has no VAE stage to take from {path}")
    payload = load_checkpoint(path, expect_model=model.name)
    source = build_model(payload)
    done = int(payload["train"].get("steps", {}).get("vae", 0))
    if not source.uses_latents or source.config.vae != model.config.vae:  # type: ignore[attr-defined]
        raise ValueError(f"{path} has no VAE of the same config to start from")
    if done < 1:
        raise ValueError(f"{path} has not trained its VAE yet")
    model.vae.load_state_dict(source.vae.state_dict())  # type: ignore[attr-defined]
    rows = [r for r in payload["train"].get("history", []) if r["stage"] == "vae"]
    return {"steps": done, "history": rows}


def _members(store: Store, data: WindowDataset) -> list[tuple[Store, slice, int]]:
    """Each file behind ``store`` (one, or a ConcatDataset's members) that ``data`` loads frames
    of, with the rows of ``data``'s frames it holds and its first frame in ``store``."""
    out = []
    for member, first in getattr(store, "members", None) or [(store, 0)]:
        lo, hi = np.searchsorted(data.index, [first, first + int(member.n_frames)])
        if hi > lo:
            out.append((member, slice(int(lo), int(hi)), int(first)))
    return out


def _latent_file(model: PolicyModel, store: Store, frames: np.ndarray, key: str) -> str | None:
    """The cache file name of ``key``'s posteriors of a file's ``frames``: a digest of the frozen
    VAE's weights, the image size, the frames and the dataset file (its path, size and time);
    None for a store without a file."""
    path = getattr(store, "path", None)
    if path is None:
        return None
    h = hashlib.sha256()
    for name, value in sorted(model.vae.state_dict().items()):  # type: ignore[attr-defined]
        h.update(name.encode())
        h.update(value.detach().cpu().contiguous().numpy().tobytes())
    stat = os.stat(path)
    h.update(f"{key}:{model.image_sizes()[key]}:{Path(path).resolve()}:{stat.st_size}:{stat.st_mtime_ns}".encode())
    h.update(np.ascontiguousarray(frames, np.int64).tobytes())
    return f"{key}-{h.hexdigest()[:20]}.npy"


def _encode_frames(model: PolicyModel, data: WindowDataset, store: Store, device: torch.device,
                   caches: list[Path], write: bool) -> None:
    """Read each image key of ``data`` from its store as the frozen VAE's packed posteriors (``lat_*``).

    Each dataset file's posteriors are read from the first of ``caches`` (folders) that holds
    them for this VAE and those frames, else encoded and, with ``write``, saved to
    ``caches[0]``, so that a resumed run, an ablation on the same VAE or a run that adds a
    dataset file skips the encoding of the files it has seen."""
    model.eval()

    def encode(images: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return model.encode_latents(torch.from_numpy(images).to(device)).cpu().numpy()

    for key in model.frame_keys():
        values, flags = [], []
        for member, rows, first in _members(store, data):
            file = _latent_file(model, member, data.index[rows] - first, key)
            hit = next((d for d in caches if file and (d / file).exists()), None)
            if hit is not None:
                assert file is not None
                values.append(np.load(hit / file))
                if key == "rgb_novel":
                    flags.append(np.load(hit / (file[:-4] + ".keyframe.npy")))
                continue
            encoded, keyframe = data.read_frames(key, encode, rows)
            values.append(encoded)
            if key == "rgb_novel":
                flags.append(keyframe)
            if write and file is not None:
                caches[0].mkdir(parents=True, exist_ok=True)
                if key == "rgb_novel":
                    _save_atomic(caches[0] / (file[:-4] + ".keyframe.npy"), keyframe)
                _save_atomic(caches[0] / file, encoded)
        data.put_frames("lat_" + key.removeprefix("rgb_"), values[0] if len(values) == 1 else np.concatenate(values),
                        np.concatenate(flags) if key == "rgb_novel" else None)


def _save_atomic(path: Path, values: np.ndarray) -> None:
    """``np.save`` through a temporary file of its own, so that an interrupted write leaves no cache
    entry and two runs filling the same cache never read half a file."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "wb") as fh:
        np.save(fh, values)
    os.replace(tmp, path)


def _collection_configs(store: Store) -> list[dict[str, Any]]:
    """The collection config of each file behind ``store`` as a dict ({} if it has none or it does not parse)."""
    out = []
    for config in getattr(store, "configs", None) or [getattr(store, "config", None)]:
        if isinstance(config, str):
            try:
                config = json.loads(config)
            except json.JSONDecodeError:
                config = None
        out.append(config if isinstance(config, dict) else {})
    return out


def _novel_angle(config: dict[str, Any]) -> float | str:
    """The novel-view angle setting recorded in a collection config, else ``adaptive``."""
    for key in ("novel_angle", "angle"):
        if key in config:
            return config[key]
    if isinstance(config.get("novel"), dict) and "angle" in config["novel"]:
        return config["novel"]["angle"]
    return "adaptive"


def _novel_settings(store: Store) -> dict[str, Any]:
    """The novel-view settings the data's files were collected with (``novel_angle``, and
    ``novel_backend`` where recorded); ValueError when the files disagree, since one model
    learns one setting."""
    configs = _collection_configs(store)
    angles = {str(_novel_angle(c)) for c in configs}
    backends = {str(c.get("novel_backend", NOVEL_BACKEND)) for c in configs}  # the default is not recorded
    if len(angles) > 1 or len(backends) > 1:
        raise ValueError(f"the datasets were collected with different novel views (angles {sorted(angles)}, "
                         f"backends {sorted(backends)}): train on files of one setting")
    settings: dict[str, Any] = {"novel_angle": _novel_angle(configs[0])}
    if "novel_backend" in configs[0]:
        settings["novel_backend"] = configs[0]["novel_backend"]
    return settings


def _data_name(data: str | Path | Sequence[str | Path] | Store) -> str | list[str]:
    """How a checkpoint records the data it trained on: the file, the files or the store."""
    if isinstance(data, (str, Path)):
        return str(data)
    return [str(d) for d in data] if isinstance(data, (list, tuple)) else repr(data)


def train(data: str | Path | Sequence[str | Path] | Store, variant: str, preset: str = "smoke", seed: int = 0,
          out: str | Path = "runs/train", resume: bool = False, *, language: Any = None,
          device: str | None = None, preset_overrides: dict[str, Any] | None = None,
          model_overrides: dict[str, Any] | None = None, progress: bool = True,
          scenes: list[str] | None = None, vae_from: str | Path | None = None) -> Path:
    """Train ``variant`` (a key of :data:`nvs_agents.models.VARIANTS`) on a dataset; returns the checkpoint path.

    ``data`` is a dataset path, several (read as one, in order) or an open store; ``language``
    embeds phrasings (default: the shared MiniLM encoder); ``model_overrides`` change config
    fields of a fresh model (e.g. ``novel_angle``, ``novel_backend``; by default they are read
    from the dataset's collection config); ``scenes`` restricts training to episodes of those
    scenes (a resumed run keeps its own); ``vae_from`` is the checkpoint of a run with the same
    VAE config whose trained VAE a fresh run starts from instead of its own VAE stage (the
    NVSPolicy ablations that keep the VAE share one).
    Started by ``torchrun``, the processes train one model data-parallel, each on its shard of
    every batch (:mod:`nvs_agents.training.distributed`); rank 0 writes the files.
    """
    if variant not in VARIANTS:
        raise ValueError(f"unknown model {variant!r}; valid: {', '.join(VARIANTS)}")
    p = get_preset(preset, **(preset_overrides or {}))
    out = Path(out)
    ckpt = out / CHECKPOINT
    dist = from_env(resolve_device(device))
    try:
        return _train(data, variant, p, seed, out, ckpt, resume, language, dist, preset_overrides, model_overrides,
                      progress and dist.main, scenes, vae_from)
    finally:
        dist.close()


def _train(data: str | Path | Sequence[str | Path] | Store, variant: str, p: Preset, seed: int, out: Path,
           ckpt: Path, resume: bool, language: Any, dist: Distributed, preset_overrides: dict[str, Any] | None,
           model_overrides: dict[str, Any] | None, progress: bool, scenes: list[str] | None,
           vae_from: str | Path | None) -> Path:
    """:func:`train` in one process of the run ``dist``."""
    dev = dist.device
    store = open_store(data) if isinstance(data, (str, Path, list, tuple)) else data
    payload = None
    if ckpt.exists():
        if not resume:
            raise FileExistsError(f"{ckpt} exists: pass resume=True (--resume) to continue it, or another out folder")
        payload = load_checkpoint(ckpt)
        if payload["variant"] != variant:
            raise ValueError(f"{ckpt} trains {payload['variant']!r}, not {variant!r}")
        model = build_model(payload)
        seed = int(payload["train"].get("seed", seed))  # a resumed run keeps its own seed and scenes
        saved = payload["train"].get("preset", {})
        if "ema" not in (preset_overrides or {}):  # ... and its weight averaging and learning-rate schedule
            p = dataclasses.replace(p, ema=float(saved.get("ema", 0.0)))
        if "lr_schedule" not in (preset_overrides or {}):
            p = dataclasses.replace(p, lr_schedule=str(saved.get("lr_schedule", "constant")))
        scenes = payload["metadata"].get("scenes", scenes)
    else:
        torch.manual_seed(seed)
        overrides = dict(model_overrides or {})
        if VARIANTS[variant][0].name == "nvspolicy":
            for field, value in _novel_settings(store).items():  # the data's angle and synthesis backend
                overrides.setdefault(field, value)
        model = make_model(variant, **overrides)
    model.to(dev)
    if vae_from is not None and payload is None:
        vae_state = _take_vae(model, vae_from)
    if language is None:
        from nvs_agents.language import shared_encoder

        language = shared_encoder()
    stats = Stats.from_dict(payload["stats"]) if payload else None
    if model.uses_state:
        c = model.config
        data_set: WindowDataset | StateDataset = StateDataset(store, language.encode, c.chunk, c.label,
                                                              c.resample_phrasing, scenes, c.drop_idle,
                                                              c.idle_action)
        stats = stats or Stats.compute(data_set.actions, data_set.robot_obs)
        if payload is None:
            raw = to_torch(data_set.all_inputs(), dev)
            model.set_normalisation(model.inputs(raw))
    else:
        c = model.config
        data_set = WindowDataset(store, model.frame_keys(), model.image_sizes(), model.context, language.encode,
                                 stats, progress=progress, scenes=scenes, defer_images=model.uses_latents,
                                 label=getattr(c, "label", "executed"),
                                 resample_phrasing=getattr(c, "resample_phrasing", False),
                                 action_chunk=getattr(c, "chunk", 1), drop_idle=getattr(c, "drop_idle", False),
                                 idle_action=getattr(c, "idle_action", 0.0))
        if payload is None and model.step_input_keys():
            model.fit_step_inputs(data_set.all_step_inputs())
    metadata = {"data": _data_name(data), "n_frames": data_set.n_frames,
                "n_annotations": len(data_set.bounds), "scenes": list(data_set.scenes),
                "data_versions": getattr(store, "versions", None)}
    batch = p.state_batch_size if model.uses_state else p.batch_size if model.uses_latents else p.image_batch_size
    dist.check_batch("the batch size", batch)
    if model.uses_latents:
        dist.check_batch("the VAE batch size", p.vae_batch)
    metadata["processes"] = dist.world
    run = _Run(model, variant, p, seed, out, stats or data_set.stats, dev, metadata,
               payload["train"] if payload else None, progress, dist)
    if vae_from is not None and payload is None:
        run.state["steps"]["vae"] = vae_state["steps"]
        run.state["history"] = vae_state["history"]
        metadata["vae_from"] = str(vae_from)
    elif payload is not None and "vae_from" in payload["metadata"]:
        metadata["vae_from"] = payload["metadata"]["vae_from"]

    if model.uses_latents:
        vae = model.vae  # type: ignore[attr-defined]
        later_started = run.state["steps"].get("policy", 0) > 0
        if not later_started and run.state["steps"].get("vae", 0) < p.vae_steps:
            pairs = collect_view_pairs(data_set, store, p.n_pairs, np.random.default_rng([seed, 1]),
                                       model.config.vae.image_size, model.config.novel_angle, progress=progress)
            vae.requires_grad_(True)

            def vae_draw() -> tuple[Any, ...]:
                x1, x2 = distorted_batch(pairs, run.rng, p.vae_batch)
                return torch.from_numpy(x1).to(dev), torch.from_numpy(x2).to(dev), run.gen

            run.stage("vae", p.vae_steps, vae, p.vae_lr, vae_draw, vae.loss)
            vae.requires_grad_(False)
            del pairs
        caches = [out / LATENTS] + ([Path(metadata["vae_from"]).parent / LATENTS] if "vae_from" in metadata else [])
        _encode_frames(model, data_set, store, dev, caches, write=dist.main)

    def policy_draw() -> tuple[Any, ...]:
        return to_torch(data_set.sample(run.rng, batch), dev), run.gen

    run.stage("policy", p.steps, model, p.lr, policy_draw, model.loss)
    run.state["done"] = True
    run.save()
    return ckpt
