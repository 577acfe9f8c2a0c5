"""The names, paths and constants of LeRobot's dataset format v3.0 that export and import share.

pyarrow is an optional extra: importing this module without it says how to install it.
"""

from __future__ import annotations

from nvs_envs.state import ROBOT_OBS_NAMES, SCENE_OBS_NAMES

try:
    import pyarrow as pa  # noqa: F401 - the export and import modules take pyarrow from here
    import pyarrow.compute as pc  # noqa: F401
    import pyarrow.parquet as pq  # noqa: F401
except ImportError as exc:  # an optional extra: say how to get it
    raise ImportError("LeRobot export and import need pyarrow: pip install 'nvs-desk[lerobot]'") from exc

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000  # files per chunk folder (LeRobot's DEFAULT_CHUNK_SIZE)
DATA_FILE_MB = 100  # a data or episodes parquet file is closed past this many MB (LeRobot's default)
VIDEO_FILE_MB = 200  # a video file is closed past this many MB (LeRobot's default)
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
INFO_PATH, STATS_PATH, TASKS_PATH = "meta/info.json", "meta/stats.json", "meta/tasks.parquet"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # the q01 ... q99 entries of LeRobot's stats
STAT_FRAMES = 100  # image stats of an episode are computed over at most this many of its frames
EPISODE_MODES = ("annotations", "whole")
UNLABELLED_TASK = "play"  # the task of frames that no annotation covers (episodes="whole")
ROBOT_TYPE = "franka_panda"
VIDEO_CODEC = "libx264"  # H.264, what every LeRobot video backend (torchcodec, pyav) decodes
PIX_FMT = "yuv420p"  # LeRobot's pixel format; it needs even image sides

#: Our vector keys -> LeRobot feature names, and the names of their entries.
VECTORS: dict[str, str] = {"robot_obs": "observation.state", "scene_obs": "observation.environment_state",
                           "rel_actions": "action", "actions": "absolute_action",
                           "clean_actions": "clean_action"}
ACTION_NAMES = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")
NAMES: dict[str, tuple[str, ...]] = {"robot_obs": ROBOT_OBS_NAMES, "scene_obs": SCENE_OBS_NAMES,
                                     "rel_actions": ACTION_NAMES, "actions": ACTION_NAMES,
                                     "clean_actions": ACTION_NAMES}
#: Our RGB keys -> LeRobot video keys.
VIDEOS: dict[str, str] = {"rgb_static": "observation.images.static", "rgb_gripper": "observation.images.gripper",
                          "rgb_novel": "observation.images.novel"}
SCALARS: dict[str, str] = {"novel_theta": "novel_theta"}
REQUIRED = ("robot_obs", "scene_obs", "rel_actions")  # what an import needs
#: LeRobot's bookkeeping features (DEFAULT_FEATURES), after the others in info.json.
DEFAULT_FEATURES: dict[str, str] = {"timestamp": "float32", "frame_index": "int64", "episode_index": "int64",
                                    "index": "int64", "task_index": "int64"}
NVS = "nvs/"  # prefix of our columns in the episodes parquet

