"""Language instructions: counts, uniqueness, held-out evaluation phrasings, sampling."""

from __future__ import annotations

import re

import numpy as np
import pytest

from nvs_envs.tasks import TASK_NAMES, eval_phrasing, get_task, sample_phrasing, train_phrasings

COLOURS = ("red", "blue", "pink")


def words(text: str) -> set[str]:
    return set(re.findall(r"[a-z]+", text.lower()))


@pytest.mark.parametrize("task", TASK_NAMES)
def test_phrasings_of_a_task(task: str) -> None:
    train = train_phrasings(task)
    ev = eval_phrasing(task)
    assert isinstance(train, tuple) and len(train) >= 8
    assert len(set(train)) == len(train)
    assert ev not in train and ev.strip().lower() not in {t.strip().lower() for t in train}
    for text in (*train, ev):
        assert text == text.strip() and text and "{" not in text and "  " not in text
        colours = words(text) & set(COLOURS)
        named = next((c for c in COLOURS if f"_{c}_" in task), None)
        assert colours == ({named} if named else set()), (task, text)


def test_no_phrasing_is_shared_between_tasks() -> None:
    owner: dict[str, str] = {}
    for task in TASK_NAMES:
        for text in (*train_phrasings(task), eval_phrasing(task)):
            key = text.lower()
            assert key not in owner, f"{text!r} used by {owner.get(key)} and {task}"
            owner[key] = task
    assert len(owner) >= 34 * 9


@pytest.mark.parametrize("task", [t for t in TASK_NAMES if t.startswith(("rotate", "push_", "move_slider"))
                                  and t != "push_into_drawer"])
def test_direction_words_match(task: str) -> None:
    right = {"right", "rightwards", "clockwise"}
    left = {"left", "leftwards", "counterclockwise", "anticlockwise"}
    want, avoid = (right, left) if task.endswith("right") else (left, right)
    for text in (*train_phrasings(task), eval_phrasing(task)):
        w = words(text)
        if task.startswith("move_slider") and "uncover" in w:  # names the side it opens, too
            continue
        assert w & want and not w & avoid, (task, text)


def test_sampling() -> None:
    task = "open_drawer"
    rng = np.random.default_rng(0)
    draws = [sample_phrasing(task, rng) for _ in range(200)]
    assert set(draws) == set(train_phrasings(task))
    again = np.random.default_rng(0)
    assert draws[:20] == [sample_phrasing(task, again, split="train") for _ in range(20)]
    assert sample_phrasing(task, rng, split="eval") == eval_phrasing(task)
    assert sample_phrasing(get_task(task), rng, split="eval") == eval_phrasing(task)


def test_bad_arguments() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="split"):
        sample_phrasing("open_drawer", rng, split="test")
    with pytest.raises(ValueError, match="valid tasks"):
        train_phrasings("open_the_drawer")
