"""nvs_agents models: shapes, the losses on hand-made tensors, the SPIL labeller on hand-made windows."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from nvs_agents.models import VARIANTS, make_model  # noqa: E402
from nvs_agents.models.heads import ActionHead, gaussian_kl, logistic_mixture_nll  # noqa: E402
from nvs_agents.models.skills import label_episode, skill_scores, to_tcp_frame  # noqa: E402
from nvs_agents.models.vae import CycleVAE, VAEConfig, forward_loss, reverse_loss  # noqa: E402

torch.set_num_threads(1)


def _state_batch(model, b: int, g: torch.Generator) -> dict:
    """A StateDataset-shaped batch: one step's inputs and its chunk of labels."""
    k = model.config.chunk
    mask = torch.ones(b, k, dtype=torch.bool)
    mask[0, -3:] = False
    return {"robot_obs": torch.randn(b, 15, generator=g), "scene_obs": torch.randn(b, 24, generator=g),
            "prev_action": torch.rand(b, 7, generator=g) * 2 - 1, "lag": torch.randn(b, 6, generator=g),
            "t": torch.randint(0, 360, (b,), generator=g), "lang": torch.randn(b, 384, generator=g),
            "actions": torch.rand(b, k, 7, generator=g) * 2 - 1, "mask": mask}


STEP_WIDTHS = {"robot_obs": 15, "prev_action": 7, "lag": 6}


def _step_inputs(model, lead: tuple[int, ...], g: torch.Generator) -> dict:
    """Random step inputs of the keys the model reads, with leading dims ``lead``."""
    return {k: torch.randint(0, 360, lead, generator=g) if k == "t" else torch.randn(*lead, STEP_WIDTHS[k], generator=g)
            for k in model.step_input_keys()}


def _batch(model, b=2, length=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    if model.uses_state:
        return _state_batch(model, b, g)
    length = length or model.context
    batch = {k: torch.randint(0, 256, (b, length, 84, 84, 3), dtype=torch.uint8, generator=g)
             for k in model.frame_keys()}
    if model.uses_latents:
        with torch.no_grad():
            batch = {"lat_" + k[4:]: model.encode_latents(v) for k, v in batch.items()}
    batch.update(actions=torch.rand(b, length, 7, generator=g) * 2 - 1,
                 skill=torch.randint(0, 3, (b, length), generator=g),
                 keyframe=torch.rand(b, length, generator=g) > 0.5, mask=torch.ones(b, length, dtype=torch.bool),
                 lang=torch.randn(b, 384, generator=g), **_step_inputs(model, (b, length), g))
    batch["mask"][0, -3:] = False
    batch["label_mask"] = batch["mask"].clone()
    return batch


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_every_variant_trains_and_acts(variant):
    torch.manual_seed(0)
    model = make_model(variant)
    out = model.loss(_batch(model), torch.Generator().manual_seed(0))
    assert torch.isfinite(out["loss"]) and out["loss"].ndim == 0
    out["loss"].backward()
    trained = [p for p in model.parameters() if p.requires_grad]
    grads = [p.grad for p in trained if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads) and any(g.abs().sum() > 0 for g in grads)
    model.eval()
    sizes = {"robot_obs": 15, "scene_obs": 24}  # the state vectors a state model reads, else images
    frame = {k: torch.randn(1, sizes[k]) if k in sizes else torch.randint(0, 256, (1, 84, 84, 3), dtype=torch.uint8)
             for k in model.inference_keys()}
    frame.update(_step_inputs(model, (1,), torch.Generator().manual_seed(1)))
    with torch.no_grad():
        feats = [model.step_features(frame) for _ in range(3)]
        action = model.act(torch.cat(feats)[None], torch.randn(1, 384), {})
    assert action.shape == (7,) and float(action.abs().max()) <= 1.0 and abs(float(action[6])) == 1.0


@pytest.mark.parametrize("variant", ["gcbc", "hulc", "nvspolicy"])
def test_image_policies_learn_no_action_where_the_label_mask_leaves_a_step_out(variant):
    torch.manual_seed(0)
    small = {"ffn": 256, "window": 6, "chunk": 3} if variant == "nvspolicy" else {}
    model = make_model(variant, **small).eval()  # no dropout: the loss is a function of the batch
    batch = _batch(model, length=6)
    g = torch.Generator().manual_seed(3)
    batch["action_chunks"] = torch.rand(2, 6, 3, 7, generator=g) * 2 - 1
    batch["chunk_mask"] = torch.ones(2, 6, 3, dtype=torch.bool)
    batch["label_mask"][1, 2] = False  # an idle step

    def action_loss(b):
        with torch.no_grad():
            return float(model.loss(b, torch.Generator().manual_seed(0))["action"])

    base = action_loss(batch)
    for row, counts in ((2, False), (3, True)):  # step 2's own labels do not count; step 3's do
        moved = {k: v.clone() for k, v in batch.items()}
        moved["actions"][1, row, :6] = -moved["actions"][1, row, :6]
        moved["action_chunks"][1, row, :, :6] = -moved["action_chunks"][1, row, :, :6]
        assert (action_loss(moved) != base) == counts, row
    unmasked = {**batch, "label_mask": batch["mask"]}
    assert action_loss(unmasked) != base
    with pytest.raises(ValueError, match="idle_action"):
        make_model(variant, idle_action=-0.1)


@pytest.mark.parametrize("semantic", [False, True])
def test_nvspolicy_estimator_reads_the_semantic_features_only_when_switched_on(semantic):
    torch.manual_seed(0)
    model = make_model("nvspolicy", ffn=256, window=6, estimator_semantic=semantic).eval()
    with torch.no_grad():  # a constant selector: s can reach the actions only through the estimator
        model.selector_out[1].weight.zero_()
    batch = _batch(model, length=6)
    moved = {**batch, "lat_static": batch["lat_static"].clone()}
    moved["lat_static"][..., :model.s_dim] += 1.0  # the posterior means of s come first
    with torch.no_grad():
        before, after = model.loss(batch)["action"], model.loss(moved)["action"]
    assert (before != after) == semantic


def test_nvspolicy_uses_the_paper_sizes_and_ablation_switches():
    full = make_model("nvspolicy")
    assert full.config.window == 15 and full.config.gamma1 == 0.2 and full.config.gamma2 == 0.01
    assert len(full.estimator.layers) == 2 and full.estimator.layers[0].self_attn.num_heads == 8
    assert not any(p.requires_grad for p in full.vae.parameters()), "the VAE is frozen in the policy stage"
    assert make_model("nvspolicy_no_fd").uses_latents is False
    assert "rgb_novel" not in make_model("nvspolicy_no_ns").frame_keys()
    assert "rgb_novel" in make_model("nvspolicy_no_pd").inference_keys()
    assert "rgb_novel" not in full.inference_keys()
    with pytest.raises(ValueError, match="novel_source"):
        make_model("nvspolicy", novel_source="genwarp")
    with pytest.raises(ValueError, match="unknown model"):
        make_model("mcil")


def test_ensembled_chunks_weigh_recent_predictions_most():
    from nvs_agents.models.heads import ensemble_chunks

    memory: dict = {}
    first = torch.tensor([[0.2] * 6 + [0.9], [0.4] * 6 + [0.9], [0.6] * 6 + [0.9]])
    np.testing.assert_allclose(ensemble_chunks(memory, first, 0.5), [0.2] * 6 + [1.0])
    second = torch.tensor([[-0.4] * 6 + [0.1], [5.0] * 6 + [0.1], [0.0] * 6 + [0.1]])
    w_old, w_new = np.exp(-0.5), 1.0  # the prediction of one step ago, and this step's
    arm = (0.4 * w_old - 0.4 * w_new) / (w_old + w_new)
    grip = (0.9 * w_old + 0.1 * w_new) / (w_old + w_new)  # P(open) < 0.5: closed
    np.testing.assert_allclose(ensemble_chunks(memory, second, 0.5), [arm] * 6 + [1.0 if grip > 0.5 else -1.0],
                               rtol=1e-6)
    assert grip < 0.5
    third = torch.tensor([[0.0] * 6 + [1.0]] * 3)
    got = ensemble_chunks(memory, third, 0.5)  # predictions for step 2 from steps 0, 1, 2; the arm clamped
    w = np.exp(-0.5 * np.array([2.0, 1.0, 0.0]))
    assert (0.6 * w[0] + 5.0 * w[1]) / w.sum() > 1.0
    np.testing.assert_allclose(got, [1.0] * 7)


def test_chunked_nvspolicy_imitates_each_step_s_next_actions():
    torch.manual_seed(0)
    model = make_model("nvspolicy", ffn=256, window=6, chunk=3)
    batch = _batch(model, length=6)
    g = torch.Generator().manual_seed(5)
    batch["action_chunks"] = torch.rand(2, 6, 3, 7, generator=g) * 2 - 1
    batch["chunk_mask"] = torch.ones(2, 6, 3, dtype=torch.bool)
    batch["chunk_mask"][1, -1, 1:] = False  # past the annotation's end
    model.eval()  # no dropout: the loss is a function of the batch

    def action_loss(b):
        with torch.no_grad():
            return float(model.loss(b, torch.Generator().manual_seed(0))["action"])

    base = action_loss(batch)
    masked = {**batch, "action_chunks": batch["action_chunks"].clone()}
    masked["action_chunks"][1, -1, 2] = -masked["action_chunks"][1, -1, 2]
    assert action_loss(masked) == base
    valid = {**batch, "action_chunks": batch["action_chunks"].clone()}
    valid["action_chunks"][1, 2, 2] = -valid["action_chunks"][1, 2, 2]
    assert action_loss(valid) != base
    frames = {**batch, "actions": -batch["actions"]}  # the per-step labels are the chunks' first entries only
    assert action_loss(frames) == base
    with pytest.raises(ValueError, match="chunk"):
        make_model("nvspolicy", chunk=0)


def test_selector_is_causal():
    """A step's skill logits and action must not depend on later frames."""
    torch.manual_seed(0)
    model = make_model("nvspolicy").eval()
    feats = torch.randn(1, 15, 5 * 32 + model.step_inputs.dim)
    lang = torch.randn(1, 384)
    with torch.no_grad():
        a = model._heads(feats, lang)
        feats2 = feats.clone()
        feats2[:, 10:] += 5.0
        b = model._heads(feats2, lang)
    torch.testing.assert_close(a[0][:, :10], b[0][:, :10])
    torch.testing.assert_close(a[1]["means"][:, :10], b[1]["means"][:, :10])
    assert not torch.allclose(a[0][:, 10:], b[0][:, 10:])


def test_reverse_loss_is_zero_when_the_decoder_ignores_r():
    torch.manual_seed(0)
    vae = CycleVAE(VAEConfig(image_size=32, channels=(8, 8, 8), hidden=16, s_dim=4, r_dim=4))
    g = torch.Generator().manual_seed(0)
    y1, y2 = torch.rand(3, 3, 32, 32), torch.rand(3, 3, 32, 32)
    ignores_r = lambda s, r: vae.decoder(s, torch.zeros_like(r))  # noqa: E731
    with torch.no_grad():
        assert float(reverse_loss(vae.posterior, ignores_r, y1, y2, g, 4)) == 0.0
        assert float(reverse_loss(vae.posterior, vae.decoder, y1, y2, g, 4)) > 0.0


def test_forward_loss_swaps_the_semantic_latents():
    """Toy codec: s = channel 0's value, r = channel 1's; decode paints them back. Near-deterministic posteriors."""
    lv = -30.0

    def encode(x):
        s, r = x[:, 0, :1, 0], x[:, 1, :1, 0]
        return s, torch.full_like(s, lv), r, torch.full_like(r, lv)

    def decode(s, r):
        img = torch.zeros(len(s), 2, 4, 4)
        img[:, 0] = s[:, :, None]
        img[:, 1] = r[:, :, None]
        return img

    def image(s, r):
        return decode(torch.tensor([[s]]), torch.tensor([[r]]))

    g = torch.Generator().manual_seed(0)
    kl_one = 0.5 * (0.3 ** 2 + np.exp(lv) - 1 - lv)
    same = forward_loss(encode, decode, image(0.3, 0.1), image(0.3, 0.9), g, sigma=1.0)
    assert float(same["recon"]) == pytest.approx(0.0, abs=1e-6)  # shared semantics: the swap changes nothing
    differ = forward_loss(encode, decode, image(0.3, 0.1), image(0.8, 0.1), g, sigma=1.0)
    # both reconstructions carry the other image's s: 16 pixels off by 0.5 each, twice, / (2 sigma^2)
    assert float(differ["recon"]) == pytest.approx(2 * 16 * 0.25 / 2, rel=1e-3)
    expected_kl = kl_one + 0.5 * (0.1 ** 2 + np.exp(lv) - 1 - lv) + 0.5 * (0.9 ** 2 + np.exp(lv) - 1 - lv) \
        + 0.5 * (0.3 ** 2 + np.exp(lv) - 1 - lv)
    assert float(same["kl"]) == pytest.approx(expected_kl, rel=1e-5)


def test_vae_loss_combines_forward_and_half_reverse():
    torch.manual_seed(0)
    vae = CycleVAE(VAEConfig(image_size=32, channels=(8, 8, 8), hidden=16, s_dim=4, r_dim=4))
    x = torch.randint(0, 256, (4, 32, 32, 3), dtype=torch.uint8)
    out = vae.loss(x, x.flip(0), torch.Generator().manual_seed(1))
    total = (out["forward"] + 0.5 * out["reverse"]).detach()
    assert float(out["loss"].detach()) == pytest.approx(float(total), rel=1e-6)
    out["loss"].backward()
    assert vae.decoder.fc[0].weight.grad is not None
    # the reverse term alone never reaches the decoder's weights
    vae.zero_grad()
    vae.loss(x, x.flip(0), torch.Generator().manual_seed(1))["reverse"].backward()
    assert all(p.grad is None or float(p.grad.abs().sum()) == 0.0 for p in vae.decoder.parameters())
    assert vae.decoder.config.image_size == 32 and vae.decoder(torch.zeros(1, 4), torch.zeros(1, 4)).shape == (
        1, 3, 32, 32)


def test_gaussian_kl_and_logistic_mixture():
    mu, lv = torch.zeros(2, 5), torch.zeros(2, 5)
    assert torch.allclose(gaussian_kl(mu, lv), torch.zeros(2))
    assert torch.allclose(gaussian_kl(mu + 1, lv, mu + 1, lv), torch.zeros(2))
    assert float(gaussian_kl(mu + 1, lv)[0]) == pytest.approx(2.5)
    # a sharp component on the target is far likelier than one elsewhere
    logits = torch.zeros(1, 2)
    near = logistic_mixture_nll(logits, torch.tensor([[0.5, 0.5]]), torch.full((1, 2), -5.0), torch.tensor([0.5]))
    far = logistic_mixture_nll(logits, torch.tensor([[-0.5, -0.5]]), torch.full((1, 2), -5.0), torch.tensor([0.5]))
    assert float(near) < 2.0 < float(far)
    head = ActionHead(8)
    params = head(torch.zeros(3, 8))
    arm, grip = head.nll(params, torch.zeros(3, 7))
    assert arm.shape == (3,) and grip.shape == (3,) and head.mode(params).shape == (3, 7)


def test_spil_labels_on_hand_made_windows():
    move = np.zeros((5, 7))
    move[:, 0] = 1.0
    move[:, 6] = 1.0
    assert np.argmax(skill_scores(move)) == 0
    turn = np.zeros((5, 7))
    turn[:, 5] = 1.0
    turn[:, 0] = 0.3
    turn[:, 6] = 1.0
    assert np.argmax(skill_scores(turn)) == 1
    grasp = move.copy()
    grasp[:, 0] = 0.2  # the arm slows down while the gripper closes
    grasp[3:, 6] = -1.0
    assert np.argmax(skill_scores(grasp)) == 2
    still = np.zeros((5, 7))
    still[:, 0] = 0.01
    still[:, 3] = 0.001  # rotation energy below 0.05 -> score -1
    assert skill_scores(still)[1] == -1.0
    # scores: translation ||(1,0,0)|| / 1.4, rotation below threshold, grasp |(-1) - 1| / 0.75
    np.testing.assert_allclose(skill_scores(grasp), [1 / 1.4, -1.0, 2 / 0.75])
    episode = np.concatenate([move, turn, grasp])
    labels = label_episode(episode)
    assert labels.shape == (15,) and labels[0] == 0 and labels[5] == 1 and labels[10] == 2
    with pytest.raises(ValueError):
        skill_scores(np.zeros((5, 6)))


def test_tcp_frame_rotation():
    a = np.zeros((1, 7))
    a[0, 0] = 1.0
    yawed = to_tcp_frame(a, np.array([[0.0, 0.0, np.pi / 2]]))
    np.testing.assert_allclose(yawed[0, :3], [0.0, -1.0, 0.0], atol=1e-12)
