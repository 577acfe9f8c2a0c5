"""The resumable results store: ``<out>/config.json`` and one flushed JSONL line per finished record.

A run killed at any moment loses at most the record being written: a resumed run checks that
the stored config is its own, cuts a line left unterminated by the kill and skips the records
already there. Chain records are keyed by chain index, per-task episodes by (task, start).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Hashable, Mapping
from pathlib import Path
from typing import Any

from nvs_envs.evaluation.agents import BUILTIN_AGENTS
from nvs_envs.provenance import versions

RecordKey = Callable[[Mapping[str, Any]], Hashable]


def chain_key(record: Mapping[str, Any]) -> int:
    """A chain record's key: its chain index."""
    return int(record["chain"])


def repair_tail(path: Path) -> None:
    """Cut an unterminated last line (a kill mid-write) so that appends start on a fresh line."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def check_stored_config(path: Path, config_json: Mapping[str, Any]) -> None:
    """ValueError naming each field where the config stored at ``path`` differs from ``config_json``."""
    stored = json.loads(path.read_text())
    if stored != dict(config_json):
        diff = sorted(k for k in set(stored) | set(config_json) if stored.get(k) != config_json.get(k))
        details = "; ".join(f"{k}: stored {stored.get(k)!r}, now {config_json.get(k)!r}" for k in diff)
        raise ValueError(f"{path.parent} holds results of another configuration ({details}); "
                         "use another output folder or the same options")


def result_versions(agent: str) -> dict[str, Any]:
    """The versions a run of ``agent`` records: torch too for a checkpoint or a user's factory."""
    return versions(*(("torch",) if agent not in BUILTIN_AGENTS else ()))


def load_records(path: str | Path, key: RecordKey = chain_key) -> dict[Any, dict[str, Any]]:
    """Finished records in a JSONL file by ``key`` (default: chains by index); a line cut short by
    a kill (the last) is ignored, any other unreadable line is an error."""
    path = Path(path)
    if not path.exists():
        return {}
    lines = path.read_text().split("\n")
    records: dict[Any, dict[str, Any]] = {}
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            if n == len(lines):  # the unterminated last line of a killed run
                break
            raise ValueError(f"{path}:{n} is not a chain record: {exc}") from exc
        records.setdefault(key(rec), rec)
    return records


class ResultStore:
    """``<out>/config.json`` and ``<out>/<name>`` (default ``chains.jsonl``): one flushed line per record."""

    def __init__(self, out: str | Path, config_json: Mapping[str, Any], resume: bool, *,
                 name: str = "chains.jsonl", key: RecordKey = chain_key) -> None:
        self.out = Path(out)
        self.key = key
        self.config_path, self.records_path = self.out / "config.json", self.out / name
        if self.records_path.exists() or self.config_path.exists():
            if not resume:
                raise FileExistsError(f"{self.out} already holds evaluation results; resume them with --resume "
                                      "(resume=True) or choose another output folder")
            if not self.config_path.exists():
                raise ValueError(f"{self.out} has {name} but no config.json: cannot check it is this "
                                 "configuration; use another output folder")
            check_stored_config(self.config_path, config_json)
        self.out.mkdir(parents=True, exist_ok=True)
        self.records = load_records(self.records_path, key)
        repair_tail(self.records_path)
        tmp = self.config_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(dict(config_json), indent=2) + "\n")
        tmp.replace(self.config_path)
        self._file = open(self.records_path, "a")

    def add(self, record: Mapping[str, Any]) -> None:
        """Append ``record`` unless its key is already stored; on disk once this returns."""
        if self.key(record) in self.records:
            return
        self.records[self.key(record)] = dict(record)
        self._file.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()


class MemoryStore:
    """Records kept in memory only (no output folder), keyed like :class:`ResultStore`."""

    def __init__(self, key: RecordKey = chain_key) -> None:
        self.key = key
        self.records: dict[Any, dict[str, Any]] = {}

    def add(self, record: Mapping[str, Any]) -> None:
        self.records.setdefault(self.key(record), dict(record))

    def close(self) -> None:
        pass
