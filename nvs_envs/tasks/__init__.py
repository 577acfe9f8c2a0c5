"""The 34 CALVIN subtasks: success oracles, the symbolic task model and language instructions."""

from nvs_envs.tasks.language import eval_phrasing, sample_phrasing, train_phrasings
from nvs_envs.tasks.predicates import TASK_NAMES, TASKS, Task, get_task
from nvs_envs.tasks.symbolic import (
    SymbolicState, apply, feasible_tasks, initial_states, symbolic_state, transitions,
)

__all__ = [
    "TASKS", "TASK_NAMES", "SymbolicState", "Task", "apply", "eval_phrasing", "feasible_tasks",
    "get_task", "initial_states", "sample_phrasing", "symbolic_state", "train_phrasings", "transitions",
]
