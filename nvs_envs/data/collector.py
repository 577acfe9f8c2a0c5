"""Play-style data: scripted experts chain randomly chosen feasible tasks into long episodes.

An episode resets the desk to a random start (``DeskEnv.reset(seed)``), then repeatedly picks
a task that the symbolic model says is feasible from the current state, runs the expert for
it until the oracle (judged from that subtask's start) reports success, ``subtask_steps``
steps pass, or the expert has been done for ``done_patience`` steps, and records every step.
Each successful subtask's frames are labelled with its task and a random training phrasing;
failed attempts stay in the data as unlabelled play. The episode ends after
``tasks_per_episode`` attempts, at its step budget, or when no task is feasible.

With ``lead_in`` (an agent spec, e.g. a trained policy), an agent given the task's phrasing
acts first in each attempt, for a length drawn from 0..``lead_in_steps``, and the expert then
takes over from wherever it left the desk: recovery demonstrations from the states a learner
visits (DAgger's point, with the expert's own trajectory as the label). Only the expert's part
is annotated; the agent's steps stay as unlabelled play.

Frame t holds the observation before step t, ``rel_actions[t]`` the action sent at t (its
gripper as +1/-1) and ``actions[t]`` the TCP pose reached after it plus the gripper (CALVIN's
absolute convention). Everything an episode draws comes from (seed, episode index), so a file
is the same whatever the number of worker processes; the parent writes episodes in index
order.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from nvs_envs import EP_LEN
from nvs_envs.data.replay import pack_state
from nvs_envs.data.store import RGB_KEYS, Annotation, check_image_size, frame_keys
from nvs_envs.data.writer import DatasetWriter
from nvs_envs.images import resize_images
from nvs_envs.pool import Backend, WorkerSpec, make_pool
from nvs_envs.provenance import package_version
from nvs_envs.scene.variants import SCENES
from nvs_envs.tasks import TASK_NAMES, feasible_tasks, get_task, sample_phrasing, symbolic_state

NOVEL_BACKEND = "warp"  # the default synthesis backend of the novel views
MAX_RESETS = 100  # random starts tried for one where a task of the pool is feasible
MAX_CYCLES_PER_DEMO = 3  # a per-task run gives up after this many cycles over the tasks per demonstration asked
ExpertFactory = Callable[..., Any]  # (task, env, rng, config) -> object with act() and done


def check_novel_backend(name: str, novel_view: bool) -> None:
    """ValueError unless ``name`` is a registered synthesis backend, and the default where no novel
    view is recorded (a backend asked for would otherwise do nothing; checked before any work starts)."""
    from nvs_envs.nvs import available_backends

    if name not in available_backends():
        raise ValueError(f"unknown novel_backend {name!r}; available: {', '.join(available_backends())}")
    if name != NOVEL_BACKEND and not novel_view:
        raise ValueError(f"novel_backend {name!r} needs the novel views recorded (novel_view, --novel-view)")


def novel_backend_entry(novel_view: bool, backend: str) -> dict[str, str]:
    """A file config's entry for the novel views' backend: none without novel views or for the
    default, so that files written before the entry existed still resume."""
    return {"novel_backend": backend} if novel_view and backend != NOVEL_BACKEND else {}


@dataclass(frozen=True)
class CollectConfig:
    """What a collection run records; stored in the file and checked on resume."""

    scenes: tuple[str, ...] = ("D",)  # episodes go round-robin over these
    seed: int = 0
    depth: bool = False  # record depth_static / depth_gripper (obs_mode rgbd)
    novel_view: bool = False  # record rgb_novel / novel_theta (NovelViewObservation)
    novel_backend: str = NOVEL_BACKEND  # the synthesis backend of the novel views ("fused", any registered)
    tasks_per_episode: int = 6  # subtask attempts per episode
    max_episode_steps: int = 6 * EP_LEN  # step budget of one episode
    subtask_steps: int = EP_LEN  # steps one attempt may take
    done_patience: int = 15  # steps to wait for the oracle after the expert's script ends
    tasks: tuple[str, ...] | None = None  # restrict the random choice to these tasks (None: all)
    expert: Mapping[str, Any] = field(default_factory=dict)  # ExpertConfig fields (noise, speed)
    images: bool = True  # record the camera images (False: state only, no rendering, several times faster)
    clean_actions: bool = True  # record the expert's action without its DART noise (the label) beside the executed one
    cycle_tasks: bool = False  # episode i starts with task i mod len(tasks), from a start where it is feasible
    image_size: int | None = None  # store the RGB images resized to this square side (None: as rendered)
    lead_in: str | None = None  # an agent spec (as nvs-eval --agent) that acts first in each attempt (recovery demos)
    lead_in_steps: int = 120  # the longest lead-in: each attempt draws its length from 0..lead_in_steps

    def __post_init__(self) -> None:
        scenes = tuple(str(s).upper() for s in self.scenes)
        bad = [s for s in scenes if s not in SCENES]
        if not scenes or bad:
            raise ValueError(f"unknown scene(s) {bad or list(self.scenes)}; valid scenes: {', '.join(SCENES)}")
        object.__setattr__(self, "scenes", scenes)
        for name in ("tasks_per_episode", "max_episode_steps", "subtask_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if (self.depth or self.novel_view) and not self.images:
            raise ValueError("depth and novel views need the camera images (images=True)")
        if self.image_size is not None and not self.images:
            raise ValueError("image_size needs the camera images (images=True)")
        check_image_size(self.image_size, self.depth)
        check_novel_backend(self.novel_backend, self.novel_view)
        if self.done_patience < 0:
            raise ValueError(f"done_patience must be >= 0, got {self.done_patience}")
        if self.tasks is not None:
            unknown = [t for t in self.tasks if t not in TASK_NAMES]
            if unknown or not self.tasks:
                raise ValueError(f"unknown task(s) {unknown or '(none given)'}; valid: {', '.join(TASK_NAMES)}")
            object.__setattr__(self, "tasks", tuple(self.tasks))
        object.__setattr__(self, "expert", dict(self.expert))
        if self.lead_in_steps < 1:
            raise ValueError(f"lead_in_steps must be >= 1, got {self.lead_in_steps}")
        if self.lead_in is not None:
            from nvs_envs.evaluation.agents import check_agent_spec

            check_agent_spec(self.lead_in)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (tuples as lists)."""
        out = dataclasses.asdict(self)
        out["scenes"] = list(self.scenes)
        out["tasks"] = None if self.tasks is None else list(self.tasks)
        if self.image_size is None:  # absent, so that files written before the field existed still resume
            del out["image_size"]
        del out["novel_backend"]
        out.update(novel_backend_entry(self.novel_view, self.novel_backend))
        if self.lead_in is None:  # absent, so that files written before lead-ins existed still resume
            del out["lead_in"], out["lead_in_steps"]
        return out


@dataclass
class EpisodeData:
    """One collected episode, ready for :meth:`DatasetWriter.append_episode`."""

    index: int
    scene: str
    seed: int  # the env's reset seed
    frames: dict[str, np.ndarray]
    annotations: list[Annotation]
    start_state: np.ndarray
    attempts: list[tuple[str, bool]]  # (task, succeeded) per subtask

    @property
    def n_steps(self) -> int:
        return len(self.frames["robot_obs"])


def episode_seeds(seed: int, index: int) -> tuple[int, np.random.Generator]:
    """The env reset seed and the generator of everything else for episode ``index``."""
    env_ss, rng_ss = np.random.SeedSequence([seed, index]).spawn(2)
    return int(env_ss.generate_state(1, np.uint32)[0]), np.random.default_rng(rng_ss)


_ENVS: dict[tuple[str, bool, str | None, bool], Any] = {}  # one env per (scene, depth, novel, images) in each process


def _env(scene: str, depth: bool, novel: str | None, images: bool):
    """The process's env of a scene, obs mode and novel-view backend (None: no novel view)."""
    key = (scene, depth, novel, images)
    if key not in _ENVS:
        from nvs_envs.envs.desk_env import DeskEnv

        obs_mode = "rgbd" if depth else "rgb" if images else "state"
        env = DeskEnv(scene=scene, obs_mode=obs_mode, language=False)
        if novel is not None:
            from nvs_envs.nvs import NovelViewObservation

            env = NovelViewObservation(env, backend=novel)
        _ENVS[key] = env
    return _ENVS[key]


_LEAD_INS: dict[tuple[str, int], Any] = {}  # one agent source per (spec, env) in each process


def _lead_in_source(spec: str, env: Any) -> Any:
    """The process's :class:`AgentSource` of lead-in agent ``spec`` acting in ``env``."""
    key = (spec, id(env))
    if key not in _LEAD_INS:
        from nvs_envs.evaluation.agents import AgentSource

        _LEAD_INS[key] = AgentSource(spec, env)
    return _LEAD_INS[key]


def _default_factory(task: str, env: Any, rng: np.random.Generator, config: Any) -> Any:
    from nvs_envs.experts import make_expert

    return make_expert(task, env, rng, config)


def _expert_config(config: CollectConfig) -> Any:
    from nvs_envs.experts import ExpertConfig

    return ExpertConfig(**config.expert)


class _Recorder:
    """Collects frames: each step closes the pending observation's frame with its actions."""

    def __init__(self, keys: tuple[str, ...]) -> None:
        self.obs_keys = [k for k in keys if k not in ("actions", "rel_actions", "clean_actions", "novel_theta")]
        self.novel, self.clean = "novel_theta" in keys, "clean_actions" in keys
        self.data: dict[str, list[np.ndarray]] = {k: [] for k in keys}
        self._pending: tuple[dict[str, Any], dict[str, Any]] | None = None

    def observe(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        self._pending = (obs, info)

    def step(self, action: np.ndarray, clean: np.ndarray, robot_obs_after: np.ndarray) -> None:
        obs, info = self._pending
        for k in self.obs_keys:
            self.data[k].append(np.asarray(obs[k]))
        if self.novel:
            self.data["novel_theta"].append(np.float32(info["novel_theta"]))
        if self.clean:
            self.data["clean_actions"].append(clean)
        self.data["rel_actions"].append(action)
        self.data["actions"].append(np.concatenate([robot_obs_after[:6], action[6:]]).astype(np.float32))

    def frames(self) -> dict[str, np.ndarray]:
        return {k: np.stack(v) for k, v in self.data.items()}


def _sendable(action: Any) -> np.ndarray:
    """The action as it is sent and recorded: float32 in [-1, 1], gripper exactly +1 or -1."""
    a = np.clip(np.asarray(action, dtype=np.float32).reshape(7), -1.0, 1.0)
    a[6] = 1.0 if a[6] > 0 else -1.0
    return a


def collect_episode(config: CollectConfig, index: int, expert_factory: ExpertFactory | None = None) -> EpisodeData:
    """Collect episode ``index`` (fully determined by ``config.seed`` and ``index``)."""
    factory = expert_factory or _default_factory
    expert_config = _expert_config(config)
    scene = config.scenes[index % len(config.scenes)]
    env_seed, rng = episode_seeds(config.seed, index)
    env = _env(scene, config.depth, config.novel_backend if config.novel_view else None, config.images)
    base = env.unwrapped
    sim = base.sim
    pool = TASK_NAMES if config.tasks is None else config.tasks
    first_task = pool[index % len(pool)] if config.cycle_tasks else None
    obs, info = env.reset(seed=env_seed, options=None if first_task is None else {"task": first_task})
    snap = sim.snapshot()
    for _ in range(MAX_RESETS):  # a restricted task pool may need another start (the env's stream goes on)
        if any(t in pool for t in feasible_tasks(symbolic_state(snap, sim.variant))):
            break
        obs, info = env.reset()
        snap = sim.snapshot()
    else:
        raise RuntimeError(f"episode {index}: none of the tasks {pool} is feasible from {MAX_RESETS} random starts")
    start_state = pack_state(base.get_state())
    rec = _Recorder(frame_keys(config.depth, config.novel_view, images=config.images, clean=config.clean_actions))
    rec.observe(obs, info)
    steps = 0
    annotations: list[Annotation] = []
    attempts: list[tuple[str, bool]] = []

    def advance(action: np.ndarray, clean: np.ndarray) -> bool:
        """Send ``action`` and record its frame; whether the current attempt's task is now done."""
        nonlocal obs, info, snap, steps
        obs, _, _, _, info = env.step(action)
        snap = sim.snapshot()
        rec.step(action, clean, snap.robot_obs)
        rec.observe(obs, info)
        steps += 1
        return oracle.success(start_snap, snap)

    while len(attempts) < config.tasks_per_episode and steps < config.max_episode_steps:
        choices = [t for t in feasible_tasks(symbolic_state(snap, sim.variant)) if t in pool]
        if not choices:
            break
        task = first_task if first_task is not None and not attempts else choices[int(rng.integers(len(choices)))]
        oracle = get_task(task)
        start_snap, success, phrasing = snap, False, None
        if config.lead_in is not None:
            phrasing = sample_phrasing(task, rng, split="train")
            agent = _lead_in_source(config.lead_in, env).for_chain(int(rng.integers(2**31)))
            agent.reset()
            for _ in range(min(int(rng.integers(config.lead_in_steps + 1)), config.max_episode_steps - steps)):
                action = _sendable(agent.act({**obs, "instruction": phrasing}))
                if success := advance(action, action):  # the agent's steps carry no expert label
                    break
        first, idle = steps, 0
        if not success:
            expert = factory(task, base, rng.spawn(1)[0], expert_config)
            for _ in range(min(config.subtask_steps, config.max_episode_steps - steps)):
                action = _sendable(expert.act())
                clean = _sendable(getattr(expert, "clean_action", action))  # a stand-in expert may have no clean action
                if success := advance(action, clean):
                    break
                idle = idle + 1 if expert.done else 0
                if idle > config.done_patience:
                    break
        attempts.append((task, success))
        if success and steps > first:  # a task the lead-in agent finished itself has no expert frames to label
            annotations.append(Annotation(first, steps, task, phrasing or sample_phrasing(task, rng, split="train")))
    return EpisodeData(index, scene, env_seed, sized_frames(rec.frames(), config.image_size), annotations,
                       start_state, attempts)


def sized_frames(frames: dict[str, np.ndarray], image_size: int | None) -> dict[str, np.ndarray]:
    """``frames`` with their RGB images resized to ``image_size`` (in the worker: less to send and compress)."""
    if image_size is None:
        return frames
    return {k: resize_images(v, image_size) if k in RGB_KEYS else v for k, v in frames.items()}


@dataclass
class CollectSummary:
    """What a collection run added and what the file holds now."""

    path: str
    new_episodes: int
    new_steps: int
    attempts: int
    successes: int
    n_episodes: int
    n_frames: int

    @property
    def success_rate(self) -> float:
        return self.successes / self.attempts if self.attempts else float("nan")


def _factory_name(factory: ExpertFactory | None) -> str:
    if factory is None:
        return "nvs_envs.experts:make_expert"
    return f"{factory.__module__}:{getattr(factory, '__qualname__', repr(factory))}"


def file_config(config: CollectConfig, expert_factory: ExpertFactory | None = None) -> dict[str, Any]:
    """The config stored in (and matched against) the dataset file: another mujoco's physics
    would not replay the stored actions, so its version is part of it, as is the digest of a
    lead-in checkpoint (a resume must not mix two policies' lead-ins under one name)."""
    out = {**config.to_dict(), "expert_factory": _factory_name(expert_factory), "mujoco": package_version("mujoco")}
    if config.lead_in is not None:
        out.update(_lead_in_checkpoint(config.lead_in, config.images))
    return out


def _lead_in_checkpoint(spec: str, images: bool) -> dict[str, str]:
    """The sha256 of lead-in ``spec``'s checkpoint file (none for a built-in or factory agent);
    ValueError where the agent reads camera images that the collection does not render."""
    from nvs_envs.evaluation.agents import checkpoint_file, default_obs_mode

    path = checkpoint_file(spec)
    if path is None:
        return {}
    if not images and default_obs_mode(spec) != "state":
        raise ValueError(f"the lead-in agent {spec} reads camera images; collect with images (without --state-only)")
    return {"lead_in_sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


class EpisodeWorker:
    """Collects episodes by index for one config (a module-level ``expert_factory`` in worker processes)."""

    def __init__(self, config: CollectConfig, expert_factory: ExpertFactory | None = None) -> None:
        self.config, self.expert_factory = config, expert_factory

    def __call__(self, index: int) -> EpisodeData:
        return collect_episode(self.config, index, self.expert_factory)


def collect(config: CollectConfig, out: str | os.PathLike, *, episodes: int | None = None, steps: int | None = None,
            per_task: int | None = None, workers: int = 1, expert_factory: ExpertFactory | None = None,
            compression: str = "lzf", progress: bool = True, backend: Backend = Backend()) -> CollectSummary:
    """Collect into ``out`` until it holds ``episodes`` episodes, at least ``steps`` steps, or
    (with ``config.cycle_tasks``) at least ``per_task`` successful demonstrations of every task.

    A file that exists is resumed (its config must match). ``workers`` > 1 runs episodes in
    that many spawned processes (``expert_factory`` must then be a module-level function);
    ``workers`` = 1 runs them in this process; ``backend=Backend("ray", address)`` runs them on
    ``workers`` Ray actors. The result is the same every way: episodes are written, and the
    target checked, in index order. A per-task run whose tasks are still
    short after MAX_CYCLES_PER_DEMO times ``per_task`` cycles over the tasks stops with an
    error that names them.
    """
    given = {k: v for k, v in (("episodes", episodes), ("steps", steps), ("per_task", per_task)) if v is not None}
    if len(given) != 1:
        raise ValueError(f"give exactly one of episodes, steps or per_task, got {sorted(given) or 'none'}")
    (mode, target), = given.items()
    if target < 1:
        raise ValueError(f"{mode} must be >= 1, got {target}")
    if mode == "per_task" and not config.cycle_tasks:
        raise ValueError("a per_task target needs config.cycle_tasks=True (episodes that start with each task in turn)")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    _expert_config(config)  # a bad expert option fails here, not in a worker
    stored = file_config(config, expert_factory)
    episode_pool = make_pool(WorkerSpec(EpisodeWorker, (config, expert_factory)), workers, backend,
                             in_process=workers == 1, label=lambda index: f"episode {index}")
    writer = DatasetWriter(out, stored, depth=config.depth, novel=config.novel_view,
                           images=config.images, clean=config.clean_actions, compression=compression,
                           image_size=config.image_size)
    summary = CollectSummary(str(out), 0, 0, 0, 0, writer.n_episodes, writer.n_frames)
    pool = TASK_NAMES if config.tasks is None else config.tasks
    counts = writer.task_counts()

    def progress_now() -> int:
        if mode == "per_task":
            return sum(min(counts[t], target) for t in pool)
        return writer.n_frames if mode == "steps" else writer.n_episodes

    def reached() -> bool:
        if mode != "per_task":
            return progress_now() >= target
        short = sorted(t for t in pool if counts[t] < target)
        if short and writer.n_episodes >= MAX_CYCLES_PER_DEMO * target * len(pool):
            raise RuntimeError(f"{out}: after {writer.n_episodes} episodes these tasks still have fewer than "
                               f"{target} successful demonstrations: "
                               + ", ".join(f"{t} ({counts[t]})" for t in short))
        return not short

    def write(data: EpisodeData) -> None:
        before = progress_now()
        writer.append_episode(data.frames, data.annotations, data.scene, data.seed, data.start_state)
        counts.update(a.task for a in data.annotations)
        summary.new_episodes += 1
        summary.new_steps += data.n_steps
        summary.attempts += len(data.attempts)
        summary.successes += sum(ok for _, ok in data.attempts)
        bar.update(progress_now() - before)
        bar.set_postfix_str(f"{writer.n_episodes} ep, {writer.n_frames} steps, "
                            f"success {100 * summary.success_rate:.1f}%")

    total = target * len(pool) if mode == "per_task" else target
    bar = tqdm(total=total, initial=min(progress_now(), total), desc=f"collect {os.fspath(out)}",
               unit={"steps": "step", "episodes": "ep", "per_task": "demo"}[mode], disable=not progress,
               dynamic_ncols=True)
    try:
        while not reached():  # a step-mode round ends when the episodes issued are expected to reach the target
            for data in episode_pool.map_ordered(_indices(writer, episodes, steps, config.max_episode_steps)):
                write(data)
                if reached():
                    break
    finally:
        episode_pool.close()
        bar.close()
        summary.n_episodes, summary.n_frames = writer.n_episodes, writer.n_frames
        writer.close()
    return summary


def _indices(writer: DatasetWriter, episodes: int | None, steps: int | None,
             max_episode_steps: int) -> Iterator[int]:
    """The episode indices to collect next, drawn as the workers have room (what is in flight is
    issued but not yet written). With a step target, none is issued once those in flight are
    expected (from the mean length so far) to reach it; episodes still in flight once the target
    is reached are discarded."""
    index = writer.n_episodes
    while episodes is None or index < episodes:
        in_flight = index - writer.n_episodes
        mean_len = writer.n_frames / writer.n_episodes if writer.n_episodes else max_episode_steps / 2
        if steps is not None and in_flight and writer.n_frames + in_flight * mean_len >= steps:
            return
        yield index
        index += 1
