"""Play-style demonstration data: the HDF5 store, the collector, replay, and CALVIN and LeRobot export/import.

The store API (``open_dataset``, ``DatasetWriter``, ``Episode``, ``Annotation``,
``DatasetError``) is light; the collector and the CALVIN and LeRobot converters load on first use.
"""

from nvs_envs.data.store import (Annotation, ConcatDataset, DatasetError, Episode, PlayDataset, frame_keys,
                                 open_dataset, open_datasets)
from nvs_envs.data.writer import DatasetWriter

__all__ = ["Annotation", "ConcatDataset", "DatasetError", "DatasetWriter", "Episode", "PlayDataset", "frame_keys",
           "open_dataset", "open_datasets"]
