"""From nothing to checked ACE-layout scenes: fetch, verify, unpack, prepare, check.

Layout under the data root::

    <data-root>/<dataset>/<Scene>/                    prepared scenes (what suites name)
    <data-root>/.scrbench-checksums.json              the checksum manifest (see ``manifest``)
    <data-root>/.scrbench-downloads/<dataset>/<file>  downloaded archives (``.part`` while incomplete)
    <data-root>/.scrbench-downloads/<dataset>/<file>.redirected   the URL a redirect led to, if any
    <data-root>/.scrbench-work/<dataset>/<stem>/      unpacked archives, removed once their scenes pass

An archive is unpacked into a hidden temporary folder that is renamed when complete, so an
interrupted unpack is never mistaken for a whole one. Scenes are written by
``write_prepared_scene``, which marks ``scene.json`` incomplete until the last frame, so
``check`` and ``run`` refuse a half-prepared scene and a rerun finishes it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from scrbench.datasets.ace_layout import METADATA_FILE, read_scene_metadata, write_scene_metadata
from scrbench.datasets.check import check_scene
from scrbench.datasets.download.archives import (
    UnpackBudget,
    UnpackLimitError,
    UnpackLimits,
    archive_stem,
    check_archive,
    end_problem,
    unpack_archive,
)
from scrbench.datasets.download.catalog import Archive, DatasetSpec, PrepareOptions, get_dataset, resolve_scenes
from scrbench.datasets.download.http import TransferLimits, download, mirrored
from scrbench.datasets.download.manifest import Manifest
from scrbench.defaults import MIRROR_ENV
from scrbench.errors import DataError, ScrbenchError
from scrbench.files import atomic_write_text, read_regular_text

DOWNLOADS_DIR = ".scrbench-downloads"
WORK_DIR = ".scrbench-work"
UNPACKED_MARKER = ".scrbench-unpacked"
_MAX_DEPTH = 3


@dataclass
class DownloadOptions:
    data_root: Path
    mirror: str | None = None
    #: Local archives to use instead of downloading (matched by file name, or the only one needed).
    archives: tuple[Path, ...] = ()
    #: A folder holding the archives under their release names.
    from_dir: Path | None = None
    force: bool = False
    keep_raw: bool = False
    prepare: PrepareOptions = field(default_factory=PrepareOptions)
    retries: int = 5
    backoff: float = 1.0
    #: Bytes one archive may unpack, and a member's ratio of unpacked to compressed bytes (None: the
    #: dataset's default, ``DatasetSpec.unpack_limits``).
    max_unpacked: int | None = None
    max_ratio: float | None = None
    #: Seconds one archive's download may take in all, and the slowest rate kept up (bytes/s over
    #: ``TransferLimits.rate_window``); see ``http.TransferLimits``.
    transfer: TransferLimits = field(default_factory=TransferLimits)
    #: Bytes one archive may download (None: ``transfer.max_bytes``, else the dataset's,
    #: ``DatasetSpec.max_download``).
    max_download: int | None = None


@dataclass
class SceneOutcome:
    dataset: str
    scene: str
    path: Path
    status: str  # "skipped" (already prepared and checked) or "prepared"
    report_lines: list[str] = field(default_factory=list)


def _redirect_note(download: Path) -> Path:
    return download.with_name(download.name + ".redirected")


def scene_dir(data_root: Path, spec: DatasetSpec, scene: str) -> Path:
    return Path(data_root) / spec.name / scene


def prepared_state(path: Path) -> tuple[str, str | None]:
    """("absent" | "incomplete" | "ok" | "failing", first problem) for a scene folder."""
    if not path.exists():
        return "absent", None
    if not (path / METADATA_FILE).is_file():
        return "incomplete", None
    try:
        read_scene_metadata(path)
    except DataError as exc:
        return "incomplete", str(exc)
    result = check_scene(path, progress=False)
    if result.ok:
        return "ok", None
    return "failing", str(result.problems[0]) if result.problems else "unreadable scene"


def _remove_prepared(path: Path) -> None:
    """Delete a scene this tool prepared (``--force``); anything else is left alone with an error."""
    try:
        meta = json.loads((path / METADATA_FILE).read_text())
    except (OSError, ValueError):
        meta = None
    if not isinstance(meta, dict) or "prepared_by" not in meta:
        raise DataError(path, "folder holds no scene prepared by scrbench; move it away to prepare the scene here")
    shutil.rmtree(path)


class Downloader:
    """One ``scrbench download`` run over one dataset; ``echo`` receives one line per step."""

    def __init__(self, spec: DatasetSpec, options: DownloadOptions, echo: Callable[[str], None] = print):
        self.spec = spec
        self.opts = options
        self.echo = echo
        self.root = Path(options.data_root)
        self.manifest = Manifest.load(self.root)
        mirror = options.mirror if options.mirror is not None else os.environ.get(MIRROR_ENV)
        self.mirror = mirror or None
        self._local = [Path(p) for p in options.archives]
        limits = spec.unpack_limits
        if options.max_unpacked is not None:
            limits = dataclasses.replace(limits, max_bytes=options.max_unpacked)
        if options.max_ratio is not None:
            limits = dataclasses.replace(limits, max_ratio=options.max_ratio)
        self.limits: UnpackLimits = limits
        cap = options.max_download or options.transfer.max_bytes or spec.max_download
        self.transfer = dataclasses.replace(options.transfer, max_bytes=cap)
        #: Archive file name -> the URL its bytes came from, when a redirect led elsewhere.
        self.redirected: dict[str, str] = {}

    # ------------------------------------------------------------------ archives

    def _local_archive(self, archive: Archive, n_needed: int) -> Path | None:
        for path in self._local:
            if path.name == archive.filename:
                return path
        if len(self._local) == 1 and n_needed == 1:
            return self._local[0]
        if self._local:
            names = ", ".join(p.name for p in self._local)
            raise ScrbenchError(f"no local archive named {archive.filename} among --archive {names}")
        if self.opts.from_dir is not None:
            candidate = Path(self.opts.from_dir) / archive.filename
            if not candidate.is_file():
                raise DataError(candidate, f"archive not found (--from {self.opts.from_dir})")
            return candidate
        return None

    def obtain(self, archive: Archive, n_needed: int) -> tuple[Path, str, bool]:
        """(path, source, ours): a local archive, or one downloaded (or cached) under the data root."""
        local = self._local_archive(archive, n_needed)
        if local is not None:
            if not local.is_file():
                raise DataError(local, "archive not found")
            return local, str(local.resolve()), False
        if archive.url is None:
            raise ScrbenchError(self.spec.manual or f"{self.spec.title} has no download link; use --from DIR")
        url = mirrored(archive.url, self.mirror)
        dest = self.root / DOWNLOADS_DIR / self.spec.name / archive.filename
        # Where a redirect led, kept beside the download so that a later run still records it.
        note = _redirect_note(dest)
        if dest.is_file():
            self.echo(f"{archive.filename}: using the download in {dest.parent}")
            if note.is_file():
                self.redirected[archive.filename] = read_regular_text(note, 64 << 10).strip()
            return dest, url, True
        self.echo(f"{archive.filename}: downloading {url}")
        note.unlink(missing_ok=True)
        fetched = download(url, dest, progress=self.opts.prepare.progress, retries=self.opts.retries,
                           backoff=self.opts.backoff, limits=self.transfer, complete=end_problem)
        notes = [f"resumed an earlier download at byte {fetched.resumed_from}"] if fetched.resumed_from else []
        if fetched.attempts > 1:
            notes.append(f"{fetched.attempts} connections")
        if fetched.final_url and fetched.final_url != url:
            self.redirected[archive.filename] = fetched.final_url
            atomic_write_text(note, fetched.final_url + "\n")
            notes.append(f"redirected to {fetched.final_url}")
        self.echo(f"{archive.filename}: {fetched.size} bytes" + (f" ({', '.join(notes)})" if notes else ""))
        return dest, url, True

    def verify(self, key: str, path: Path, ours: bool) -> str:
        """Manifest size + sha256 (when recorded), then every member; a bad download is deleted (one
        past an unpack limit is kept: it may be whole, and a rerun with a higher limit uses it)."""
        try:
            digest = self.manifest.verify(key, path, progress=self.opts.prepare.progress)
            check_archive(path, limits=self.limits)
        except UnpackLimitError:
            raise
        except DataError as exc:
            if ours:
                path.unlink(missing_ok=True)
                _redirect_note(path).unlink(missing_ok=True)
                raise DataError(exc.source, f"{exc.problem}; the download was deleted, rerun to fetch it again") \
                    from None
            raise
        return digest

    def unpack(self, archive: Archive, path: Path, digest: str) -> Path:
        """The unpacked archive's folder; one a previous run left complete is reused if it came from
        the same archive (its sha256 is kept in a marker file written just before the rename)."""
        work = self.root / WORK_DIR / self.spec.name
        final = work / archive_stem(archive.filename)
        marker = final / UNPACKED_MARKER
        if not self.opts.force and marker.is_file() and marker.read_text().strip() == digest:
            return final
        shutil.rmtree(final, ignore_errors=True)
        tmp = work / f".{final.name}.unpack-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        self.echo(f"{archive.filename}: unpacking")
        budget = UnpackBudget(self.limits)
        try:
            unpack_archive(path, tmp, check_content=False, budget=budget)  # verify() read it all
            if self.spec.nested_zips:
                self._unpack_nested(tmp, path, budget)
            (tmp / UNPACKED_MARKER).write_text(digest + "\n")
            os.replace(tmp, final)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return final

    def _unpack_nested(self, folder: Path, outer: Path, budget: UnpackBudget) -> None:
        """Unpack the zips inside an unpacked archive next to themselves, then drop them (their bytes
        go back to the budget, which counts what is on disk)."""
        for inner in sorted(folder.rglob("*.zip")):
            try:
                unpack_archive(inner, inner.parent, budget=budget)
            except DataError as exc:
                raise type(exc)(f"{outer} ({inner.relative_to(folder)})", exc.problem) from None
            size = inner.stat().st_size
            inner.unlink()
            budget.release(size)

    def locate(self, unpacked: Path, scene: str, archive: Archive) -> Path:
        """The raw scene folder inside an unpacked archive."""
        names = self.spec.folder_names(scene)
        level = [unpacked]
        for _ in range(_MAX_DEPTH + 1):
            for name in names:
                for folder in level:
                    if folder.name == name and self.spec.is_raw(folder):
                        return folder
            level = [child for folder in level for child in sorted(folder.iterdir()) if child.is_dir()]
        # An archive of one scene may hold the scene's files at its top.
        if self._one_scene(archive) and self.spec.is_raw(unpacked):
            return unpacked
        raise DataError(self._archive_label(archive), f"no {self.spec.title} scene {scene!r} in the archive "
                                                      f"(looked for a folder named {' or '.join(names)})")

    def _redirect(self, archive: Archive) -> dict[str, str]:
        """``{"redirected_to": URL}`` when the archive's bytes came from another URL than asked."""
        final = self.redirected.get(archive.filename)
        return {"redirected_to": final} if final else {}

    def _one_scene(self, archive: Archive) -> bool:
        return sum(self.spec.archive(s).filename == archive.filename for s in self.spec.scenes) == 1

    def _archive_label(self, archive: Archive) -> str:
        return f"{self.spec.name}/{archive.filename}"

    # ------------------------------------------------------------------ scenes

    def run(self, scenes: list[str]) -> list[SceneOutcome]:
        outcomes: list[SceneOutcome] = []
        todo: list[str] = []
        for scene in scenes:
            out = scene_dir(self.root, self.spec, scene)
            state, problem = prepared_state(out)
            if state == "ok" and not self.opts.force:
                self.echo(f"{self.spec.name}/{scene}: already prepared and checked, skipped (--force redoes it)")
                outcomes.append(SceneOutcome(self.spec.name, scene, out, "skipped"))
                continue
            if state == "failing" and not self.opts.force:
                raise DataError(out, f"prepared scene fails `scrbench check` ({problem}); rerun with --force "
                                     "to prepare it again")
            todo.append(scene)
        groups: dict[str, tuple[Archive, list[str]]] = {}
        for scene in todo:
            archive = self.spec.archive(scene)
            groups.setdefault(archive.filename, (archive, []))[1].append(scene)
        if groups:
            self.echo(f"{self.spec.title}: check the dataset's license before use: {self.spec.license_url}")
        for archive, group in groups.values():
            outcomes += self._run_archive(archive, group, len(groups))
        return outcomes

    @contextmanager
    def _unconfirmed(self, key: str, archive: Archive, path: Path, ours: bool) -> Iterator[None]:
        """Where an archive is unpacked and its scenes prepared and checked: a DataError there (an
        unpack limit excepted: the archive may be whole) deletes a download of ours that no checksum
        confirms yet, with its unpacked copy, so that no rerun reuses an archive that never gave a
        checked scene (a cut or wrong file); a recorded archive or a local one is kept."""
        try:
            yield
        except UnpackLimitError:
            raise
        except DataError as exc:
            if not ours or key in self.manifest.archives or not path.exists():
                raise
            path.unlink(missing_ok=True)
            _redirect_note(path).unlink(missing_ok=True)
            shutil.rmtree(self.root / WORK_DIR / self.spec.name / archive_stem(archive.filename), ignore_errors=True)
            raise DataError(exc.source, f"{exc.problem}; the download {path.name} gave no checked scene and was "
                                        "deleted, rerun to fetch it again") from None

    def _run_archive(self, archive: Archive, scenes: list[str], n_needed: int) -> list[SceneOutcome]:
        key = self._archive_label(archive)
        path, source, ours = self.obtain(archive, n_needed)
        digest = self.verify(key, path, ours)
        with self._unconfirmed(key, archive, path, ours):
            unpacked = self.unpack(archive, path, digest)
            raws = {scene: self.locate(unpacked, scene, archive) for scene in scenes}
        outcomes = []
        for scene in scenes:
            out = scene_dir(self.root, self.spec, scene)
            if self.opts.force and out.exists():
                _remove_prepared(out)
            with self._unconfirmed(key, archive, path, ours):
                report = self.spec.prepare(raws[scene], out, scene, self.opts.prepare)
                result = check_scene(out, progress=self.opts.prepare.progress)
                if not result.ok:
                    # Mark it unfinished again, so that neither `run` nor a rerun takes it for complete.
                    meta = json.loads((out / METADATA_FILE).read_text())
                    write_scene_metadata(out, {**meta, "incomplete": True})
                    raise DataError(out, f"prepared scene fails `scrbench check` ({len(result.problems)} problems, "
                                         f"first: {result.problems[0]})")
            # The unpacked folder prepare read from is temporary: name the archive instead.
            meta = json.loads((out / METADATA_FILE).read_text())
            write_scene_metadata(out, {**meta, "source": source, "archive": key, **self._redirect(archive)})
            self.echo(f"{self.spec.name}/{scene}: prepared and checked ({'; '.join(report.lines())})")
            outcomes.append(SceneOutcome(self.spec.name, scene, out, "prepared", report.lines()))
        self.manifest.record(key, path, digest, source, **self._redirect(archive))
        if not self.opts.keep_raw:
            shutil.rmtree(unpacked, ignore_errors=True)
        return outcomes


def download_dataset(
    dataset: str, scenes: list[str] | None, options: DownloadOptions, echo: Callable[[str], None] = print
) -> list[SceneOutcome]:
    """Fetch, verify, unpack, prepare and check ``scenes`` of ``dataset`` (all when None)."""
    spec = get_dataset(dataset)
    if options.prepare.depth and not spec.supports_depth:
        raise ScrbenchError(f"--depth is only offered for 7scenes (not {spec.name})")
    return Downloader(spec, options, echo).run(resolve_scenes(spec, scenes))
