"""Files of a cache entry served before the entry is complete: a build publishes its weights as soon as they are
written, while its ONNX export and IR are still being made (the recalibration before the weights is 90 % of it).

A published file stays in the build's staging folder; a marker ``<root>/.early/<key>.json`` (``entry.json``'s
form, naming that folder) tells every server process where it is. It goes when the entry is complete or the build
failed (start-up removes any left). A published file is checked and opened like an entry's (``open_file``).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path
from typing import Any

from easnet_search.io import atomic_write_bytes, sha256_file
from easnet_search.service.cache_entry import KEY_RE, Entry, file_signature, parse_entry

log = logging.getLogger("easnet_search.service.cache")

EARLY_DIR = ".early"


def _checked_as(key: str) -> str:
    """The name the published files of ``key`` are checked under (the entry's own checks are under ``key``)."""
    return f"early:{key}"


class EarlyFiles:
    """``ArtifactCache``'s files published before their entry is complete (a mixin: it uses the cache's root and
    file checks, declared here)."""

    root: Path
    _verified: dict[str, dict[str, tuple[tuple[int, ...], str]]]

    def _check_files(self, entry: Entry) -> str | None:
        """Why ``entry``'s files differ from what it says (``ArtifactCache._check_files``)."""
        raise NotImplementedError

    def _early_marker(self, key: str) -> Path:
        return self.root / EARLY_DIR / f"{key}.json"

    def clear_early(self) -> None:
        """Remove every marker (at start-up, with the staging folders they point into)."""
        shutil.rmtree(self.root / EARLY_DIR, ignore_errors=True)
        (self.root / EARLY_DIR).mkdir()

    def publish_early(self, key: str, folder: Path) -> None:
        """Serve the files now in the staging ``folder`` of ``key``'s build before the build ends (they are final)."""
        built = [p for p in sorted(folder.iterdir()) if p.is_file() and not p.name.startswith(".")]
        files = {p.name: {"bytes": p.stat().st_size, "sha256": sha256_file(p)} for p in built}
        if not files:
            return
        doc = {"key": key, "files": files, "meta": {"folder": folder.name}}
        (self.root / EARLY_DIR).mkdir(exist_ok=True)
        atomic_write_bytes(self._early_marker(key), json.dumps(doc, indent=2).encode())
        log.info("published %s of %s before its build ends", ", ".join(files), key)

    def drop_early(self, key: str) -> None:
        """Forget what ``key``'s build published (its entry is complete, or its build failed)."""
        self._early_marker(key).unlink(missing_ok=True)
        self._verified.pop(_checked_as(key), None)

    def early_entry(self, key: str) -> Entry | None:
        """What ``key``'s build in flight has published (as an ``Entry`` of its staging folder), or None."""
        if not KEY_RE.fullmatch(key):
            return None
        try:
            entry = parse_entry(key, self._early_marker(key).read_bytes())
        except (OSError, ValueError):
            return None
        folder = str(entry.meta.get("folder", ""))
        if not folder.startswith(f".staging-{key}-") or "/" in folder or os.sep in folder:
            log.warning("ignoring an early-files marker of %s naming folder %r", key, folder)
            return None
        # checked under a key of its own: a problem here is the build's to fix, not a reason to drop the entry
        entry = Entry(key=_checked_as(key), path=self.root / folder, files=entry.files, meta=entry.meta)
        problem = self._check_files(entry)
        if problem is not None:
            log.warning("not serving the early files of %s: %s", key, problem)
            return None
        return entry

    def known_early_sha256(self, key: str) -> dict[str, str] | None:
        """``early_sha256`` when nothing of ``key`` is published (one ``stat``: it may run on the event loop), else
        None: ask ``early_sha256``, which reads and checks what was."""
        try:
            os.stat(self._early_marker(key))
        except FileNotFoundError:
            return {}
        except OSError:
            pass  # unreadable: ``early_sha256`` decides
        return None

    def early_sha256(self, key: str) -> dict[str, str]:
        """File name -> SHA-256 of what ``key``'s build in flight has published (empty: nothing)."""
        entry = self.early_entry(key)
        return {} if entry is None else {name: entry.sha256(name) for name in entry.files}

    def open_early(self, key: str, name: str) -> tuple[Entry, Any] | None:
        """``key``'s published file ``name``, checked and open (as ``open_file`` gives an entry's), or None."""
        entry = self.early_entry(key)
        if entry is None or name not in entry.files:
            return None
        try:
            handle = open(entry.file(name), "rb")
        except FileNotFoundError:  # the build ended meanwhile (its folder renamed or removed)
            return None
        st = os.fstat(handle.fileno())
        if self._verified.get(_checked_as(key), {}).get(name) != (file_signature(st), entry.sha256(name)):
            handle.close()
            return None
        return entry, handle
