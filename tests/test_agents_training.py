"""nvs_agents training: windows, a smoke run whose loss falls, determinism, resume, checkpoints."""

from __future__ import annotations

import csv

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from agents_fakes import FakeLanguage, make_store  # noqa: E402

from nvs_agents.models import make_model  # noqa: E402
from nvs_agents.training.checkpoint import (  # noqa: E402
    CheckpointError, build_model, load_checkpoint, save_checkpoint,
)
from nvs_agents.models.vae import VAEConfig  # noqa: E402
from nvs_agents.training.data import Stats, WindowDataset  # noqa: E402
from nvs_agents.training.trainer import get_preset, train  # noqa: E402

torch.set_num_threads(1)
FAST = {"steps": 12, "batch_size": 2, "image_batch_size": 2, "vae_steps": 4, "vae_batch": 4, "n_pairs": 8,
        "log_every": 2, "ckpt_every": 4}
SMALL = {"ffn": 256, "window": 8}  # a smaller NVSPolicy keeps the tests quick


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    st, _ = make_store(tmp_path_factory.mktemp("data") / "play.h5", n_episodes=2, length=30)
    return st


def _rows(out, stage="policy"):
    with open(out / "loss.csv") as fh:
        return [r for r in csv.DictReader(fh) if r["stage"] == stage]


def test_windows_labels_keyframes_and_stats(store):
    data = WindowDataset(store, ("rgb_static", "rgb_novel"), {"rgb_static": 84, "rgb_novel": 84}, 8,
                         FakeLanguage().encode, progress=False)
    assert data.frames["rgb_static"].shape == (60, 84, 84, 3) and data.keyframe[0] and not data.keyframe.all()
    assert set(np.unique(data.skill)) == {0, 1, 2}
    batch = data.sample(np.random.default_rng(0), 5)
    assert batch["rgb_static"].shape == (5, 8, 84, 84, 3) and batch["lang"].shape == (5, 384)
    assert batch["mask"].all() and batch["actions"].shape == (5, 8, 7)
    np.testing.assert_allclose(data.stats.action_mean, store.read("rel_actions", 0, 60).mean(0), rtol=1e-5)
    again = Stats.from_dict(data.stats.to_dict())
    np.testing.assert_allclose(again.robot_obs_std, data.stats.robot_obs_std, rtol=1e-6)
    long = WindowDataset(store, (), {}, 40, FakeLanguage().encode, progress=False)  # longer than an annotation
    b = long.sample(np.random.default_rng(0), 3)
    assert b["mask"].sum(1).tolist() == [30, 30, 30]
    with pytest.raises(ValueError, match="rgb_depth"):
        WindowDataset(store, ("rgb_depth",), {}, 8, FakeLanguage().encode)


def test_deferred_images_load_encoded_a_chunk_at_a_time(store):
    keys, sizes = ("rgb_static", "rgb_novel"), {"rgb_static": 84, "rgb_novel": 84}
    eager = WindowDataset(store, keys, sizes, 8, FakeLanguage().encode, progress=False)
    lazy = WindowDataset(store, keys, sizes, 8, FakeLanguage().encode, progress=False, chunk=7, defer_images=True)
    assert lazy.nbytes() == 0 and not lazy.keyframe.any()
    chunks = []

    def mean_colour(images):
        chunks.append(len(images))
        return images.reshape(len(images), -1, 3).mean(1).astype(np.float32)

    lazy.load_frames("rgb_novel", transform=mean_colour, name="lat_novel")
    lazy.load_frames("rgb_static")
    assert max(chunks) <= 7 and sum(chunks) == eager.n_frames  # never more than a chunk of images at once
    np.testing.assert_array_equal(lazy.keyframe, eager.keyframe)  # keyframes come from the images read
    np.testing.assert_array_equal(lazy.frames["rgb_static"], eager.frames["rgb_static"])
    np.testing.assert_allclose(lazy.frames["lat_novel"], mean_colour(eager.frames["rgb_novel"]), rtol=1e-6)
    assert "rgb_novel" not in lazy.frames


def test_windows_carry_clean_labels_step_inputs_and_resampled_phrasings(store):
    from nvs_agents.training.state_data import StateDataset
    from nvs_envs.tasks import train_phrasings

    data = WindowDataset(store, (), {}, 8, FakeLanguage().encode, progress=False, label="clean",
                         resample_phrasing=True)
    np.testing.assert_array_equal(data.actions, store.read("clean_actions", 0, 60))
    np.testing.assert_array_equal(data.executed, store.read("rel_actions", 0, 60))
    state = StateDataset(store, FakeLanguage().encode, chunk=1)  # the state policy's own derivation
    every = data.all_step_inputs()
    for key, theirs in (("prev_action", state.prev_action), ("lag", state.lag), ("t", state.t)):
        np.testing.assert_allclose(every[key], theirs, atol=1e-5, err_msg=key)
    batch = data.sample(np.random.default_rng(1), 64)
    first = batch["t"][:, 0]
    assert (batch["t"] == first[:, None] + np.arange(8)).all() and batch["robot_obs"].shape == (64, 8, 15)
    tasks = {a.task.decode() if isinstance(a.task, bytes) else a.task for a in store.annotations}
    allowed = {tuple(v) for t in tasks for v in FakeLanguage().encode(train_phrasings(t))}
    drawn = {tuple(v) for v in batch["lang"]}
    assert drawn <= allowed and len(drawn) > len(store.annotations)  # paraphrases beyond each annotation's own
    with pytest.raises(ValueError, match="unknown label"):
        WindowDataset(store, (), {}, 8, FakeLanguage().encode, label="noisy")


def test_windows_carry_the_next_actions_of_each_frame_within_its_annotation():
    store = _ArrayStore()  # its images hold their frame's index
    data = WindowDataset(store, ("rgb_static",), {"rgb_static": 4}, 3, FakeLanguage().encode, progress=False,
                         action_chunk=4)
    batch = data.sample(np.random.default_rng(2), 64)
    assert batch["action_chunks"].shape == (64, 3, 4, 7) and batch["chunk_mask"].shape == (64, 3, 4)
    actions = store.arrays["rel_actions"]
    stop_of = {int(a.start): int(a.stop) for a in store.annotations}
    for w in range(64):
        first = int(batch["rgb_static"][w, 0, 0, 0, 0])
        stop = stop_of[first - int(batch["t"][w, 0])]  # the window's annotation
        for i in range(3):
            for k in range(4):
                frame = first + i + k
                assert batch["chunk_mask"][w, i, k] == (frame < stop)
                if frame < stop:
                    np.testing.assert_array_equal(batch["action_chunks"][w, i, k], actions[frame])
    assert not batch["chunk_mask"].all()


def test_windows_leave_the_expert_s_idle_steps_out_of_their_label_mask():
    from nvs_agents.training.data import idle_steps

    store = _ArrayStore()
    clean = store.arrays["rel_actions"].copy()
    clean[::3, :6] = 0.0  # the arm holds still at every third frame ...
    clean[::6, :6] = 0.1  # ... or, at every sixth, only corrects a little
    clean[:, 6] = np.sign(store.arrays["robot_obs"][:, 14])  # the gripper command stays as it is
    clean[9, 6] = -clean[9, 6]  # except where it changes, which is no idle step
    store.arrays["clean_actions"] = clean
    store.keys = (*store.keys, "clean_actions")
    every = WindowDataset(store, ("rgb_static",), {"rgb_static": 4}, 3, FakeLanguage().encode, progress=False,
                          label="clean", action_chunk=4)
    batch = every.sample(np.random.default_rng(0), 64)
    assert (batch["label_mask"] == batch["mask"]).all()
    for threshold in (0.0, 0.15):
        data = WindowDataset(store, ("rgb_static",), {"rgb_static": 4}, 3, FakeLanguage().encode, progress=False,
                             label="clean", action_chunk=4, drop_idle=True, idle_action=threshold)
        batch = data.sample(np.random.default_rng(0), 64)
        frame = batch["rgb_static"][..., 0, 0, 0].astype(int)  # the images hold their frame's index
        idle = (frame % 3 == 0) & ((frame % 6 != 0) | (threshold > 0)) & (frame != 9)
        assert idle.any()
        np.testing.assert_array_equal(batch["label_mask"], batch["mask"] & ~idle)
        np.testing.assert_array_equal(data.idle, idle_steps(clean[data.index], data.robot_obs, threshold))
        np.testing.assert_array_equal(batch["actions"], every.sample(np.random.default_rng(0), 64)["actions"])
        assert (np.abs(batch["action_chunks"][..., 1:, :6]).max(-1) == 0).any()  # idle steps stay in the chunks
    del store.arrays["clean_actions"]
    store.keys = store.keys[:-1]
    with pytest.raises(ValueError, match="drop_idle=false"):
        WindowDataset(store, (), {}, 3, FakeLanguage().encode, progress=False, drop_idle=True)


class _ArrayStore:
    """Three 20-frame episodes (D, D, A) whose images encode their frame index, partly annotated."""

    def __init__(self):
        from agents_fakes import Annotation, Episode

        n = 60
        self.n_frames = n
        self.keys = ("rgb_static", "rgb_novel", "rel_actions", "robot_obs", "scene_obs")
        self.arrays = {"rgb_static": np.broadcast_to(np.arange(n, dtype=np.uint8)[:, None, None, None],
                                                     (n, 4, 4, 3)).copy(),
                       "rgb_novel": np.zeros((n, 4, 4, 3), np.uint8),
                       "rel_actions": np.random.default_rng(0).uniform(-1, 1, (n, 7)).astype(np.float32),
                       "robot_obs": np.random.default_rng(1).normal(size=(n, 15)).astype(np.float32),
                       "scene_obs": np.zeros((n, 24), np.float32)}
        self.episodes = [Episode(0, 0, 20, "D", 0), Episode(1, 20, 40, "D", 1), Episode(2, 40, 60, "A", 2)]
        # overlapping annotations in episode 0, none over frames 10-14 and 30-39
        self.annotations = [Annotation(2, 8, "open_drawer", "open the drawer", 0),
                            Annotation(5, 10, "close_drawer", "close the drawer", 0),
                            Annotation(22, 30, "turn_on_led", "turn on the led", 1),
                            Annotation(40, 60, "turn_off_led", "turn off the led", 2)]

    def read(self, key, start, stop):
        return self.arrays[key][start:stop]


def test_windows_load_only_annotated_frames_of_chosen_scenes():
    store = _ArrayStore()
    data = WindowDataset(store, ("rgb_static",), {"rgb_static": 4}, 4, FakeLanguage().encode, progress=False,
                         scenes=["D"], chunk=3)
    assert data.scenes == ("D",) and data.index.tolist() == [*range(2, 10), *range(22, 30)]
    np.testing.assert_array_equal(data.frames["rgb_static"][:, 0, 0, 0], data.index)
    np.testing.assert_array_equal(data.actions, store.arrays["rel_actions"][data.index])
    np.testing.assert_allclose(data.stats.action_mean, store.arrays["rel_actions"][data.index].mean(0), rtol=1e-5)
    assert data.bounds.tolist() == [[0, 6], [3, 8], [8, 16]]
    batch = data.sample(np.random.default_rng(0), 64)
    for frames, lang, mask in zip(batch["rgb_static"][..., 0, 0, 0], batch["lang"], batch["mask"]):
        ann = next(a for a in store.annotations if np.allclose(lang, FakeLanguage().encode([a.phrasing])[0]))
        assert ann.start <= frames[0] and frames[mask].max() < ann.stop  # windows stay in their annotation
    every = WindowDataset(store, ("rgb_static",), {"rgb_static": 4}, 4, FakeLanguage().encode, progress=False)
    assert every.scenes == ("A", "D") and len(every.index) == 36
    with pytest.raises(ValueError, match=r"scenes \['B'\] are not in the dataset"):
        WindowDataset(store, (), {}, 4, FakeLanguage().encode, progress=False, scenes=["B"])


def test_nvspolicy_smoke_run_loss_falls(store, tmp_path):
    ckpt = train(store, "nvspolicy", "smoke", seed=0, out=tmp_path, language=FakeLanguage(), progress=False,
                 preset_overrides={"steps": 30, "vae_steps": 6, "n_pairs": 8, "log_every": 3, "ckpt_every": 30},
                 model_overrides=SMALL)
    vae = _rows(tmp_path, "vae")
    assert float(vae[-1]["recon"]) < float(vae[0]["recon"])
    pol = _rows(tmp_path)
    first = np.mean([float(r["action"]) for r in pol[:2]])
    last = np.mean([float(r["action"]) for r in pol[-2:]])
    assert last < first - 1.0, (first, last)
    assert (tmp_path / "loss.png").stat().st_size > 1000
    payload = load_checkpoint(ckpt, expect_model="nvspolicy")
    assert payload["variant"] == "nvspolicy" and payload["config"]["novel_angle"] == "adaptive"
    assert payload["train"]["steps"] == {"vae": 6, "policy": 30} and payload["train"]["done"]
    model = build_model(payload)
    for k, v in model.state_dict().items():
        torch.testing.assert_close(v, payload["state_dict"][k])


def test_ablation_starts_from_a_trained_vae(store, tmp_path):
    fast = {**FAST, "vae_steps": 3}
    teacher = train(store, "nvspolicy", "smoke", seed=0, out=tmp_path / "a", language=FakeLanguage(),
                    progress=False, preset_overrides=fast, model_overrides=SMALL)
    ckpt = train(store, "nvspolicy_no_ns", "smoke", seed=1, out=tmp_path / "b", language=FakeLanguage(),
                 progress=False, preset_overrides=fast, model_overrides=SMALL, vae_from=teacher)
    a, b = load_checkpoint(teacher), load_checkpoint(ckpt)
    assert b["train"]["steps"] == {"vae": 3, "policy": FAST["steps"]} and b["metadata"]["vae_from"] == str(teacher)
    assert [r for r in b["train"]["history"] if r["stage"] == "vae"] == \
        [r for r in a["train"]["history"] if r["stage"] == "vae"]
    for k in (k for k in a["state_dict"] if k.startswith("vae.")):
        torch.testing.assert_close(a["state_dict"][k], b["state_dict"][k])  # frozen after the VAE stage
    with pytest.raises(ValueError, match="no VAE stage"):
        train(store, "nvspolicy_no_fd", "smoke", out=tmp_path / "c", language=FakeLanguage(), progress=False,
              preset_overrides=fast, model_overrides=SMALL, vae_from=teacher)
    with pytest.raises(ValueError, match="same config"):
        train(store, "nvspolicy_no_ns", "smoke", out=tmp_path / "d", language=FakeLanguage(), progress=False,
              preset_overrides=fast, model_overrides={**SMALL, "vae": VAEConfig(s_dim=8)}, vae_from=teacher)


class _CountingStore:
    """The store, counting the image frames read from it."""

    def __init__(self, store):
        self._store, self.image_frames = store, 0

    def __getattr__(self, name):
        return getattr(self._store, name)

    def read(self, key, start, stop):
        self.image_frames += (stop - start) * key.startswith("rgb_")
        return self._store.read(key, start, stop)


def test_encoded_latents_are_cached_for_resumes_and_runs_on_the_same_vae(store, tmp_path):
    fast = {**FAST, "vae_steps": 3, "steps": 6}
    kw = {"language": FakeLanguage(), "progress": False, "model_overrides": SMALL}
    teacher = train(store, "nvspolicy", "smoke", seed=0, out=tmp_path / "a", preset_overrides=fast, **kw)
    cached = sorted(p.name for p in (tmp_path / "a" / "latents").iterdir())
    assert len(cached) == 4 and sum(".keyframe." in n for n in cached) == 1, cached  # 3 views + novel flags
    counting = _CountingStore(store)
    resumed = train(counting, "nvspolicy", "smoke", out=tmp_path / "a", resume=True,
                    preset_overrides={**fast, "steps": 12}, **kw)
    assert counting.image_frames == 0  # no image read again
    fresh = train(store, "nvspolicy", "smoke", seed=0, out=tmp_path / "b", preset_overrides={**fast, "steps": 12},
                  **kw)
    for k, v in load_checkpoint(fresh)["state_dict"].items():  # the cache changes nothing that is learned
        torch.testing.assert_close(load_checkpoint(resumed)["state_dict"][k], v, rtol=0, atol=0)
    counting = _CountingStore(store)
    train(counting, "nvspolicy_no_ns", "smoke", seed=1, out=tmp_path / "c", preset_overrides=fast, vae_from=teacher,
          **kw)
    assert counting.image_frames == 0 and not (tmp_path / "c" / "latents").exists()
    counting = _CountingStore(store)
    train(counting, "nvspolicy", "smoke", seed=5, out=tmp_path / "d", preset_overrides=fast, **kw)
    assert counting.image_frames > 0  # another VAE: its own posteriors
    assert set(p.name for p in (tmp_path / "d" / "latents").iterdir()).isdisjoint(cached)


def test_a_run_on_several_files_encodes_only_the_files_it_has_not_seen(store, tmp_path):
    import shutil

    from nvs_envs.data import ConcatDataset

    later, later_path = make_store(tmp_path / "later.h5", n_episodes=1, length=30, seed=4)
    fast = {**FAST, "vae_steps": 3, "steps": 6}
    kw = {"language": FakeLanguage(), "progress": False, "model_overrides": SMALL, "preset_overrides": fast}
    teacher = train(store, "nvspolicy", "smoke", seed=0, out=tmp_path / "a", **kw)
    seen, new = _CountingStore(store), _CountingStore(later)
    both = train(ConcatDataset([seen, new]), "nvspolicy", "smoke", seed=1, out=tmp_path / "b", vae_from=teacher, **kw)
    assert seen.image_frames == 0 and new.image_frames == 3 * later.n_frames  # the earlier file's cache is read
    assert len(list((tmp_path / "b" / "latents").iterdir())) == 4  # the new file's 3 views + novel flags
    assert load_checkpoint(both)["metadata"]["n_annotations"] == len(store.annotations) + len(later.annotations)
    (tmp_path / "bare").mkdir()
    shutil.copy(teacher, tmp_path / "bare" / "checkpoint.pt")  # the same VAE, no cache beside it
    fresh = train(ConcatDataset([store, later]), "nvspolicy", "smoke", seed=1, out=tmp_path / "c",
                  vae_from=tmp_path / "bare" / "checkpoint.pt", **kw)
    for k, v in load_checkpoint(fresh)["state_dict"].items():  # cached and encoded posteriors train alike
        torch.testing.assert_close(load_checkpoint(both)["state_dict"][k], v, rtol=0, atol=0)
    for other in ({"novel_angle": 20}, {"novel_backend": "fused"}):  # one model learns one kind of novel view
        mixed = ConcatDataset([store, later])
        mixed.configs = [{"novel_angle": "adaptive"}, {"novel_angle": "adaptive", **other}]
        with pytest.raises(ValueError, match="different novel views"):
            train(mixed, "nvspolicy", "smoke", out=tmp_path / "d", **kw)
    state = train([store.path, later_path], "state", "smoke", out=tmp_path / "e", language=FakeLanguage(),
                  progress=False, preset_overrides=FAST)
    assert load_checkpoint(state)["metadata"]["data"] == [str(store.path), str(later_path)]


def test_deterministic_and_resumable(store, tmp_path):
    lang = FakeLanguage()
    a = train(store, "gcbc", "smoke", seed=3, out=tmp_path / "a", language=lang, progress=False,
              preset_overrides=FAST)
    b = train(store, "gcbc", "smoke", seed=3, out=tmp_path / "b", language=lang, progress=False,
              preset_overrides=FAST)
    half = train(store, "gcbc", "smoke", seed=3, out=tmp_path / "c", language=lang, progress=False,
                 preset_overrides={**FAST, "steps": 6})
    with pytest.raises(FileExistsError, match="resume"):
        train(store, "gcbc", "smoke", seed=3, out=tmp_path / "c", language=lang, progress=False)
    c = train(store, "gcbc", "smoke", seed=3, out=tmp_path / "c", resume=True, language=lang, progress=False,
              preset_overrides=FAST)
    assert half == c
    sa, sb, sc = (load_checkpoint(p)["state_dict"] for p in (a, b, c))
    for k in sa:
        torch.testing.assert_close(sa[k], sb[k], rtol=0, atol=0)
        torch.testing.assert_close(sa[k], sc[k], rtol=0, atol=0)
    assert _rows(tmp_path / "a") == _rows(tmp_path / "c")
    other = train(store, "gcbc", "smoke", seed=4, out=tmp_path / "d", language=lang, progress=False,
                  preset_overrides=FAST)
    assert not torch.equal(load_checkpoint(other)["state_dict"]["head.proj.weight"], sa["head.proj.weight"])


def _plain_whole_and_resumed(store, tmp_path, fields):
    """GCBC runs of FAST's steps in ``raw`` (the preset as it is) and ``a`` (with ``fields``), and one
    with ``fields`` trained for half the steps in ``b``, then resumed to all of them without restating
    ``fields``."""
    lang, changed = FakeLanguage(), {**FAST, **fields}
    runs = [train(store, "gcbc", "smoke", seed=3, out=tmp_path / out, language=lang, progress=False,
                  preset_overrides=preset) for out, preset in (("raw", FAST), ("a", changed),
                                                              ("b", {**changed, "steps": 6}))]
    resumed = train(store, "gcbc", "smoke", seed=3, out=tmp_path / "b", resume=True, language=lang, progress=False,
                    preset_overrides={"steps": FAST["steps"]})
    return runs[0], runs[1], resumed


def test_checkpoints_hold_the_weights_moving_average_and_resume_exactly(store, tmp_path):
    raw, whole, resumed = _plain_whole_and_resumed(store, tmp_path, {"ema": 0.5})  # the run's own averaging goes on
    sr, sa, sb = (load_checkpoint(p) for p in (raw, whole, resumed))
    assert _rows(tmp_path / "raw") == _rows(tmp_path / "a")  # averaging changes what is saved, not the training
    for k in sa["state_dict"]:
        torch.testing.assert_close(sa["state_dict"][k], sb["state_dict"][k], rtol=0, atol=0)
        torch.testing.assert_close(sa["train"]["raw_weights"][k], sr["state_dict"][k], rtol=0, atol=0)
    key = "head.proj.weight"
    assert not torch.equal(sa["state_dict"][key], sr["state_dict"][key])
    assert sa["train"]["preset"]["ema"] == 0.5


def test_a_cosine_schedule_decays_the_learning_rate_to_zero_and_a_resume_keeps_it(store, tmp_path):
    flat, whole, extended = _plain_whole_and_resumed(store, tmp_path, {"lr_schedule": "cosine"})
    rates = [float(r["lr"]) for r in _rows(tmp_path / "a")]
    peak = get_preset("smoke").lr
    assert rates == sorted(rates, reverse=True) and rates[0] < peak and rates[-1] < 0.05 * peak
    assert {float(r["lr"]) for r in _rows(tmp_path / "raw")} == {peak}
    # extended, the run keeps its cosine, now over the new total of steps
    assert [float(r["lr"]) for r in _rows(tmp_path / "b")][3:] == rates[3:]
    sa, sf, sb = (load_checkpoint(p) for p in (whole, flat, extended))
    assert sb["train"]["preset"]["lr_schedule"] == "cosine"
    key = "head.proj.weight"
    assert not torch.equal(sa["state_dict"][key], sf["state_dict"][key])
    with pytest.raises(ValueError, match="lr_schedule"):
        get_preset("smoke", lr_schedule="linear")


def test_the_moving_average_keeps_frozen_weights_exact(store, tmp_path):
    ckpt = train(store, "nvspolicy", "smoke", seed=0, out=tmp_path, language=FakeLanguage(), progress=False,
                 preset_overrides={**FAST, "vae_steps": 3, "ema": 0.9}, model_overrides=SMALL)
    payload = load_checkpoint(ckpt)
    saved, raw = payload["state_dict"], payload["train"]["raw_weights"]
    vae = [k for k in saved if k.startswith("vae.")]
    assert vae and all(torch.equal(saved[k], raw[k]) for k in vae)  # the VAE the latents were encoded with
    assert not torch.equal(saved["head.proj.weight"], raw["head.proj.weight"])  # the policy is averaged


def test_snapshots_keep_an_agent_of_every_period(store, tmp_path):
    ckpt = train(store, "gcbc", "smoke", seed=3, out=tmp_path, language=FakeLanguage(), progress=False,
                 preset_overrides={**FAST, "snapshot_every": 5, "ckpt_every": 100})
    snaps = sorted((tmp_path / "snapshots").iterdir())
    assert [p.name for p in snaps] == ["policy_000005.pt", "policy_000010.pt"]
    five, ten, last = (load_checkpoint(p) for p in (*snaps, ckpt))
    assert five["train"]["steps"] == {"policy": 5} and "optimizer" not in five["train"]
    key = "head.proj.weight"
    assert not torch.equal(five["state_dict"][key], ten["state_dict"][key])
    assert not torch.equal(ten["state_dict"][key], last["state_dict"][key])  # 12 steps in all
    build_model(ten)
    with pytest.raises(ValueError, match="invalid preset"):
        get_preset("smoke", snapshot_every=-1)


def test_checkpoint_errors(tmp_path):
    model = make_model("gcbc")
    path = save_checkpoint(tmp_path / "m.pt", model, "gcbc", {"x": [1.0]})
    with pytest.raises(CheckpointError, match="expected 'hulc'"):
        load_checkpoint(path, expect_model="hulc")
    payload = torch.load(path, weights_only=True)
    payload["model_version"] = 99
    torch.save(payload, tmp_path / "v.pt")
    with pytest.raises(CheckpointError, match="version 99"):
        load_checkpoint(tmp_path / "v.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not an nvs_agents checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")


def test_presets_and_bad_names():
    assert get_preset("cpu").steps > get_preset("smoke").steps
    with pytest.raises(ValueError, match="valid: smoke, cpu, full"):
        get_preset("huge")
    with pytest.raises(ValueError, match="unknown model"):
        train("nowhere.h5", "mcil")


def test_cli_trains_and_refuses_to_overwrite(store, tmp_path, monkeypatch, capsys):
    from nvs_agents import cli

    monkeypatch.setenv("NVS_AGENTS_CACHE", str(tmp_path / "cache"))
    args = ["--data", str(store.path), "--model", "gcbc", "--out", str(tmp_path / "run"), "--steps", "4"]
    assert cli.main(args) == 0
    assert (tmp_path / "run" / "checkpoint.pt").is_file() and (tmp_path / "run" / "loss.csv").is_file()
    assert cli.main(args) == 2 and "--resume" in capsys.readouterr().err
    assert cli.main([*args, "--resume", "--steps", "6"]) == 0
    assert load_checkpoint(tmp_path / "run" / "checkpoint.pt")["train"]["steps"]["policy"] == 6
    assert cli.main(["--data", str(tmp_path / "none.h5"), "--model", "gcbc", "--out", str(tmp_path / "x")]) == 2
    with pytest.raises(SystemExit):
        cli.main(["--data", "x", "--model", "mcil", "--out", "y"])
