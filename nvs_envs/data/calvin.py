"""Export a play dataset to CALVIN's folder layout and import one back (spec section 7).

The folder is one CALVIN split (like CALVIN's ``training/``): ``episode_XXXXXXX.npz`` per
frame (actions, rel_actions, robot_obs, scene_obs; rgb_static, rgb_gripper, clean_actions,
depth_static and depth_gripper, rgb_novel and novel_theta when recorded), ``ep_start_end_ids.npy``
(inclusive frame ranges), ``ep_lens.npy``, ``scene_info.npy`` ({"calvin_scene_X": [first,
last]}), ``statistics.yaml`` (mean, std, min, max of robot_obs, scene_obs, actions and
rel_actions, and CALVIN's ``act_min_bound`` / ``act_max_bound`` of the absolute actions; no
hydra ``_target_`` transform entries) and
``lang_annotations/auto_lang_ann.npy`` with ``language.ann``, ``language.task``,
``info.indx`` (inclusive (start, end) pairs) and, given a sentence encoder, ``language.emb``
(float32, one (1, D) embedding per annotation, as CALVIN's language datasets read it);
``lang_annotations/new_playtable_validation.yaml`` (each task's evaluation phrasing) and, with
an encoder, ``lang_annotations/embeddings.npy`` ({task: {"emb": (1, 1, D), "ann": [phrasing]}},
what CALVIN's rollouts condition on). This package has no encoder of its own (it stays free of
torch): installed packages offer one under the entry-point group ``nvs_desk.text_encoders``
(``nvs-desk[agents]`` offers MiniLM), see :func:`find_text_encoder`. CALVIN keeps each scene's
frames contiguous, so episodes are written grouped by scene (in file order within a scene).
Two extra files, which CALVIN code ignores, keep what its layout has no place for:
``ep_seeds.npy`` and ``ep_start_states.npy``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path

import numpy as np
from tqdm import tqdm

from nvs_envs.data.store import DatasetError, PlayDataset, frame_keys, open_dataset
from nvs_envs.data.writer import DatasetWriter
from nvs_envs.scene.variants import SCENES
from nvs_envs.tasks import TASK_NAMES
from nvs_envs.tasks.language import eval_phrasing

VECTOR_KEYS = ("robot_obs", "scene_obs", "actions", "rel_actions")
CALVIN_WINDOW = 64  # CALVIN's language windows are at most this many frames, ending at the task's end
SCENE_PREFIX = "calvin_scene_"
ENCODER_GROUP = "nvs_desk.text_encoders"  # entry points: factories of texts -> (N, D) float32 embeddings
VALIDATION_YAML = "new_playtable_validation.yaml"

TextEncoder = Callable[[Sequence[str]], np.ndarray]


def find_text_encoder() -> tuple[str, TextEncoder] | None:
    """(name, encoder) of the first (by name) sentence encoder that an installed package offers
    under ENCODER_GROUP and whose dependencies are installed (its factory raises ImportError
    where they are not), or None."""
    for ep in sorted(metadata.entry_points(group=ENCODER_GROUP), key=lambda ep: ep.name):
        try:
            return ep.name, ep.load()()
        except ImportError:
            continue
    return None


def _embed(encoder: TextEncoder, texts: Sequence[str]) -> np.ndarray:
    """(N, 1, D) float32 embeddings of ``texts``, CALVIN's shape for a sentence's embedding."""
    emb = np.asarray(encoder(list(texts)), dtype=np.float32)
    if emb.ndim != 2 or len(emb) != len(texts):
        raise ValueError(f"a text encoder must return (N, D) embeddings for N texts; got shape {emb.shape} "
                         f"for {len(texts)} texts")
    return emb[:, None, :]


def _npz(path: Path, compress: bool, arrays: dict[str, np.ndarray]) -> None:
    (np.savez_compressed if compress else np.savez)(path, **arrays)


def export_calvin(src: str | os.PathLike | PlayDataset, out_dir: str | os.PathLike, *,
                  max_window: int | None = CALVIN_WINDOW, compress: bool = False, progress: bool = True,
                  encoder: TextEncoder | None = None) -> Path:
    """Write dataset ``src`` as a CALVIN split folder ``out_dir`` (which must be empty or absent).

    Language windows longer than ``max_window`` keep their last ``max_window`` frames (CALVIN's
    convention); ``max_window=None`` keeps whole windows. With ``encoder`` (texts -> (N, D)
    embeddings, e.g. from :func:`find_text_encoder`) the annotations and the evaluation
    phrasings are embedded too.
    """
    ds = src if isinstance(src, PlayDataset) else open_dataset(src)
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out}: export folder is not empty")
    if max_window is not None and max_window < 1:
        raise ValueError(f"max_window must be >= 1 or None, got {max_window}")
    (out / "lang_annotations").mkdir(parents=True, exist_ok=True)
    order = sorted(ds.episodes, key=lambda e: (e.scene, e.index))
    new_start: dict[int, int] = {}
    ranges, seeds, states = [], [], []
    scene_info: dict[str, list[int]] = {}
    stats = {k: _Moments() for k in VECTOR_KEYS}
    frame = 0
    with tqdm(total=ds.n_frames, unit="frame", desc=f"export {out}", disable=not progress) as bar:
        for ep in order:
            data = ds.window(ep.start, ep.stop)
            new_start[ep.index] = frame
            for t in range(len(ep)):
                _npz(out / f"episode_{frame + t:07d}.npz", compress, {k: v[t] for k, v in data.items()})
            for k in VECTOR_KEYS:
                stats[k].add(data[k])
            ranges.append((frame, frame + len(ep) - 1))
            seeds.append(ep.seed)
            states.append(ds.start_state(ep.index))
            span = scene_info.setdefault(SCENE_PREFIX + ep.scene, [frame, frame])
            span[1] = frame + len(ep) - 1
            frame += len(ep)
            bar.update(len(ep))
    np.save(out / "ep_start_end_ids.npy", np.array(ranges, dtype=np.int64).reshape(-1, 2))
    np.save(out / "ep_lens.npy", np.array([b - a + 1 for a, b in ranges], dtype=np.int64))
    np.save(out / "scene_info.npy", scene_info, allow_pickle=True)
    np.save(out / "ep_seeds.npy", np.array(seeds, dtype=np.int64))
    if any(s is not None for s in states):
        width = len(next(s for s in states if s is not None))
        np.save(out / "ep_start_states.npy", np.stack([np.full(width, np.nan) if s is None else s for s in states]))
    (out / "statistics.yaml").write_text(_statistics_yaml(stats))
    indx, ann, task = [], [], []
    for a in sorted(ds.annotations, key=lambda a: (new_start[a.episode], a.start)):
        offset = new_start[a.episode] - ds.episodes[a.episode].start
        end = a.stop - 1 + offset
        start = a.start + offset if max_window is None else max(a.start + offset, end - max_window + 1)
        indx.append((start, end))
        ann.append(a.phrasing)
        task.append(a.task)
    lang = {"language": {"ann": ann, "task": task}, "info": {"indx": indx}}
    phrasings = {t: [eval_phrasing(t)] for t in TASK_NAMES}
    (out / "lang_annotations" / VALIDATION_YAML).write_text(
        "# each task's evaluation phrasing (nvs-collect export)\n"
        + "".join(f"{t}: [{json.dumps(p[0])}]\n" for t, p in phrasings.items()))  # JSON strings are YAML
    if encoder is not None:
        lang["language"]["emb"] = _embed(encoder, ann)
        embeddings = {t: {"emb": _embed(encoder, p), "ann": p} for t, p in phrasings.items()}
        np.save(out / "lang_annotations" / "embeddings.npy", embeddings, allow_pickle=True)
    np.save(out / "lang_annotations" / "auto_lang_ann.npy", lang, allow_pickle=True)
    return out


class _Moments:
    """Running mean, std, min and max of vectors."""

    def __init__(self) -> None:
        self.n, self.s, self.ss, self.lo, self.hi = 0, 0.0, 0.0, None, None

    def add(self, x: np.ndarray) -> None:
        x = np.asarray(x, np.float64)
        self.n += len(x)
        self.s = self.s + x.sum(0)
        self.ss = self.ss + (x * x).sum(0)
        self.lo = x.min(0) if self.lo is None else np.minimum(self.lo, x.min(0))
        self.hi = x.max(0) if self.hi is None else np.maximum(self.hi, x.max(0))

    def summary(self) -> dict[str, np.ndarray]:
        mean = self.s / max(self.n, 1)
        return {"mean": mean, "std": np.sqrt(np.maximum(self.ss / max(self.n, 1) - mean**2, 0.0)),
                "min": self.lo, "max": self.hi}


def _statistics_yaml(stats: dict[str, _Moments]) -> str:
    lines = ["# per-dimension statistics of the exported frames (nvs-collect export)"]
    for key, m in stats.items():
        if not m.n:
            continue
        lines.append(f"{key}:")
        for name, vec in m.summary().items():
            lines.append(f"  {name}: {_yaml_list(vec)}")
    if stats["actions"].n:  # CALVIN's bounds of the absolute actions, read by its action normalisers
        summary = stats["actions"].summary()
        lines += [f"act_min_bound: {_yaml_list(summary['min'])}", f"act_max_bound: {_yaml_list(summary['max'])}"]
    return "\n".join(lines) + "\n"


def _yaml_list(vec: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.8g}" for v in vec) + "]"


def _scene_of(start: int, stop: int, scene_info: dict, default: str | None, where: Path) -> str:
    for name, (a, b) in scene_info.items():
        if a <= start and stop <= b and str(name).startswith(SCENE_PREFIX):
            letter = str(name)[len(SCENE_PREFIX):].upper()
            if letter in SCENES:
                return letter
    if default is None:
        raise DatasetError(f"{where}: no scene_info entry covers frames {start}..{stop}; pass a default scene")
    return default


def import_calvin(src_dir: str | os.PathLike, out: str | os.PathLike, *, scene: str | None = None,
                  compression: str = "lzf", progress: bool = True) -> Path:
    """Read a CALVIN split folder into a dataset file ``out``.

    Episodes come from ``ep_start_end_ids.npy``, scenes from ``scene_info.npy`` (``scene`` is
    the fallback), labels from ``lang_annotations/auto_lang_ann.npy`` (windows that cross an
    episode boundary are dropped). Rerunning into the same ``out`` continues an interrupted import.
    """
    src = Path(src_dir)
    ids_path = src / "ep_start_end_ids.npy"
    if not ids_path.exists():
        raise DatasetError(f"{src}: not a CALVIN split folder (no ep_start_end_ids.npy)")
    if scene is not None and scene.upper() not in SCENES:
        raise ValueError(f"unknown scene {scene!r}; valid scenes: {', '.join(SCENES)}")
    ranges = sorted((int(a), int(b)) for a, b in np.load(ids_path).reshape(-1, 2))
    info_path = src / "scene_info.npy"
    scene_info = np.load(info_path, allow_pickle=True).item() if info_path.exists() else {}
    seeds = np.load(src / "ep_seeds.npy") if (src / "ep_seeds.npy").exists() else None
    states = np.load(src / "ep_start_states.npy") if (src / "ep_start_states.npy").exists() else None
    lang_path = src / "lang_annotations" / "auto_lang_ann.npy"
    labels: list[list[dict]] = [[] for _ in ranges]
    if lang_path.exists():
        lang = np.load(lang_path, allow_pickle=True).item()
        starts = np.array([a for a, _ in ranges])
        for (s, e), text, task in zip(lang["info"]["indx"], lang["language"]["ann"], lang["language"]["task"]):
            i = int(np.searchsorted(starts, int(s), side="right")) - 1
            if i >= 0 and int(e) <= ranges[i][1]:
                labels[i].append({"start": int(s) - ranges[i][0], "stop": int(e) - ranges[i][0] + 1,
                                  "task": str(task), "phrasing": str(text)})
    first = _load_frame(src, ranges[0][0]) if ranges else {}
    flags = {"depth": "depth_static" in first, "novel": "rgb_novel" in first, "images": "rgb_static" in first,
             "clean": "clean_actions" in first}
    keys = frame_keys(flags["depth"], flags["novel"], images=flags["images"], clean=flags["clean"])
    config = {"source": "calvin", "calvin_dir": str(src.resolve()), "default_scene": scene}
    with DatasetWriter(out, config, **flags, compression=compression) as writer, \
            tqdm(total=len(ranges), initial=writer.n_episodes, unit="ep", desc=f"import {src}",
                 disable=not progress) as bar:
        for i in range(writer.n_episodes, len(ranges)):
            a, b = ranges[i]
            steps = [_load_frame(src, t) for t in range(a, b + 1)]
            missing = [k for k in keys if any(k not in s for s in steps)]
            if missing:
                raise DatasetError(f"{src}: frames {a}..{b} lack {missing}")
            frames = {k: np.stack([s[k] for s in steps]) for k in keys}
            state = None if states is None or np.isnan(states[i]).all() else states[i]
            writer.append_episode(frames, labels[i], _scene_of(a, b, scene_info, scene and scene.upper(), src),
                                  -1 if seeds is None else int(seeds[i]), state)
            bar.update(1)
    return Path(out)


def _load_frame(src: Path, t: int) -> dict[str, np.ndarray]:
    path = src / f"episode_{t:07d}.npz"
    try:
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: cannot read frame {t} ({exc})") from None
