"""Export a play dataset as a LeRobotDataset (format v3.0) and import one back.

LeRobot's policies (ACT, Diffusion Policy, ...) train from its own layout, and its recorded
datasets should train ours, so both directions exist. The layout is written here with pyarrow
and imageio-ffmpeg (the ``lerobot`` package pins an older torch, so it is no dependency); it
follows lerobot 0.4.4 (``src/lerobot/datasets/utils.py``, ``lerobot_dataset.py``):

    meta/info.json                      codebase_version v3.0, fps, features, path templates, totals
    meta/stats.json                     per feature: min, max, mean, std, count, q01 ... q99
    meta/tasks.parquet                  one row per task string (the pandas index) -> task_index
    meta/episodes/chunk-000/file-000.parquet   one row per episode: length, frame range, tasks,
                                        data and video file indices, video from/to timestamps,
                                        stats/<feature>/<stat>, and the nvs/... columns below
    data/chunk-000/file-000.parquet     one row per frame (index, episode_index, frame_index,
                                        timestamp, task_index and the features)
    videos/<camera key>/chunk-000/file-000.mp4   the camera's frames of every episode in turn

Features: ``observation.state`` = robot_obs, ``observation.environment_state`` = scene_obs,
``action`` = rel_actions (what the env steps with), ``absolute_action`` = actions,
``clean_action`` = clean_actions, ``observation.images.{static,gripper,novel}`` (H.264
videos), ``novel_theta``. The extra names start with neither ``observation`` nor ``action``,
so LeRobot's policies ignore them. Depth is not exported (v3.0 has no float image type).

LeRobot has one task per frame; our episodes hold several annotated subtasks between
unannotated play. ``episodes="annotations"`` (the default) makes each annotation one LeRobot
episode (its frames, its phrasing as the task); ``episodes="whole"`` keeps our episodes, each
frame's task being the phrasing of the annotation over it (the latest-starting one where
several overlap) or ``unlabelled_task``. The episodes parquet keeps what LeRobot has no place
for, in columns it ignores: ``nvs/scene``, ``nvs/seed``, ``nvs/start_state`` (the simulator
state of the episode's first frame; for an annotation, replayed from its episode's start and
checked against the record), ``nvs/ann_{start,stop,task,phrasing}`` (the annotations, frames
counted from the episode's start), ``nvs/source_episode`` and ``nvs/source_start``.

Import reads a v3.0 dataset with those three vector features (ours, or recorded with LeRobot
from this desk). Without the nvs/ columns the scene is the ``scene`` argument, each run of
one task in an episode becomes an annotation (its string as task and phrasing), the absolute
actions are the next frame's TCP pose (the last frame repeats its own) and replay starts from
the first frame's observation vectors, as for imported CALVIN data.
"""

from nvs_envs.data.lerobot.export import LeRobotExportConfig, export_lerobot
from nvs_envs.data.lerobot.importer import import_lerobot

__all__ = ["LeRobotExportConfig", "export_lerobot", "import_lerobot"]
