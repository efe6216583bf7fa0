"""A per-scan file cache: the registration stage's reduced scans and ICP target models on disk, with only
the working set in memory (issue 21, bounded memory).

:class:`ScanStore` is a ``MutableMapping`` {scan index: object}: every object set is written through to
one file (pickle, protocol 5) under its folder, and the last ``keep`` objects set or read stay in memory
(least recently used out first). The registration stage (core/registration/stage.py) sees only the
mapping; the session injects it (app/session.py). An object is written once (a reduced scan when it
comes in, a model when its scan is first placed); reading it again after it left the working set is one
file read. Objects are not to be changed in place after they were set (a change would not reach the file).
"""

from __future__ import annotations

import pickle
import shutil
from collections import OrderedDict
from collections.abc import Iterator, MutableMapping
from pathlib import Path


class ScanStore(MutableMapping):
    """{int: object} kept in ``folder/<name>_<index>.pkl``, the last ``keep`` of them in memory too."""

    def __init__(self, folder: str | Path, name: str, keep: int = 16):
        if keep < 1:
            raise ValueError(f"scan store {name}: keep must be >= 1, got {keep}")
        self.folder = Path(folder)  # made at the first write (nothing is written before a scan comes in)
        self.name = name
        self.keep = int(keep)
        self._keys: set[int] = set()
        self._hot: OrderedDict[int, object] = OrderedDict()
        self.reads = 0  # file reads (objects that had left the working set)
        self.writes = 0

    def _path(self, key: int) -> Path:
        return self.folder / f"{self.name}_{int(key):06d}.pkl"

    def _touch(self, key: int, value) -> None:
        self._hot[key] = value
        self._hot.move_to_end(key)
        while len(self._hot) > self.keep:
            self._hot.popitem(last=False)

    def __setitem__(self, key: int, value) -> None:
        key = int(key)
        if key in self._hot and self._hot[key] is value:  # the same object set again (one store, two users)
            self._hot.move_to_end(key)
            return
        if not self._keys:
            self.folder.mkdir(parents=True, exist_ok=True)
        with open(self._path(key), "wb") as fh:
            pickle.dump(value, fh, protocol=5)
        self.writes += 1
        self._keys.add(key)
        self._touch(key, value)

    def __getitem__(self, key: int):
        key = int(key)
        if key in self._hot:
            self._hot.move_to_end(key)
            return self._hot[key]
        if key not in self._keys:
            raise KeyError(key)
        with open(self._path(key), "rb") as fh:
            value = pickle.load(fh)
        self.reads += 1
        self._touch(key, value)
        return value

    def __delitem__(self, key: int) -> None:
        key = int(key)
        if key not in self._keys:
            raise KeyError(key)
        self._keys.discard(key)
        self._hot.pop(key, None)
        self._path(key).unlink(missing_ok=True)

    def __contains__(self, key) -> bool:
        return key in self._keys

    def __iter__(self) -> Iterator[int]:
        return iter(sorted(self._keys))

    def __len__(self) -> int:
        return len(self._keys)

    def remove(self) -> None:
        """Delete the files (the end of a run) and forget everything."""
        for k in list(self._keys):
            self._path(k).unlink(missing_ok=True)
        self._keys.clear()
        self._hot.clear()
        try:
            self.folder.rmdir()
        except OSError:
            pass


def remove_folder(folder: str | Path) -> None:
    """Remove a scan-store folder and what is left in it (a run that ended early)."""
    shutil.rmtree(folder, ignore_errors=True)
