"""One copy of a FINISHED run's files: the MLflow artifact store is the record.

:func:`akgvp.harness.runner.run_one` logs the best checkpoint (``checkpoint/<name>``), the
evaluation's files (``eval/``) and the Rerun recordings (``rerun/<name>.rrd``) of every run.
Once the run is FINISHED (its digest is skipped from then on, so it is never resumed)
:func:`drop_local_copies` deletes the local files that MLflow holds (the same name and size in
the run's artifact listing), all but :data:`KEPT`: the best checkpoint, leaving a pointer
``checkpoints/<name>.mlflow.json`` (tracking URI, run id, artifact path, sha256) that ``akgvp
viz`` / ``akgvp evaluate`` follow (:func:`akgvp.rl.checkpoint.resolve_checkpoint`), the
recordings, and the resume checkpoint ``checkpoints/last.pt`` (weights + optimiser state, never
logged). What stays local is small: config, curves, progress, ``eval/episodes.csv`` and
``eval/metrics.json``. An unfinished run keeps everything, so it resumes from ``last.pt``.
"""

from __future__ import annotations

from pathlib import Path

from ..io import atomic_write_json
from ..rl.checkpoint import POINTER_SUFFIX, pointer_path, sha256

#: Logged files that stay in the run folder too: the per-episode results (a few KB), read first.
KEPT = ("eval/episodes.csv",)


def _logged_sizes(client, run_id: str, folder: str) -> dict[str, int]:
    """``{file name: bytes}`` of the run's artifacts directly under ``folder``."""
    return {Path(a.path).name: int(a.file_size or 0) for a in client.list_artifacts(run_id, folder) if not a.is_dir}


def _candidates(run_dir: Path) -> list[tuple[Path, str]]:
    """(local file, the artifact folder run_one logs it to), as :func:`akgvp.harness.runner.run_one` logs."""
    ckpts = [*sorted((run_dir / "checkpoints").glob("*")), *sorted(run_dir.glob("*"))]  # best.pt; a test backend's own
    out = [(f, "checkpoint") for f in ckpts if f.is_file() and not f.name.endswith(POINTER_SUFFIX)]
    out += [(f, "eval") for f in sorted((run_dir / "eval").glob("*")) if f.relative_to(run_dir).as_posix() not in KEPT]
    return out + [(f, "rerun") for f in sorted((run_dir / "eval").glob("**/*.rrd"))]


def drop_local_copies(run_dir: str | Path, client, run_id: str, tracking_uri: str) -> list[Path]:
    """Delete the local duplicates of a FINISHED run's logged files (see the module docstring);
    returns what was deleted. Call only after the run is marked FINISHED."""
    run_dir, dropped, sizes = Path(run_dir), [], {}
    for local, folder in _candidates(run_dir):
        sizes.setdefault(folder, _logged_sizes(client, run_id, folder))
        if not local.is_file() or sizes[folder].get(local.name) != local.stat().st_size:
            continue
        if folder == "checkpoint":  # followed by akgvp viz / evaluate
            atomic_write_json(pointer_path(local), {"tracking_uri": tracking_uri, "run_id": run_id,
                                                    "artifact_path": f"checkpoint/{local.name}", "sha256": sha256(local),
                                                    "bytes": local.stat().st_size})
        local.unlink()
        dropped.append(local)
    last = run_dir / "checkpoints" / "last.pt"
    if last.is_file() and any((run_dir / "checkpoints").glob(f"*{POINTER_SUFFIX}")):
        last.unlink()  # the resume state of a run that is never resumed again
        dropped.append(last)
    return dropped
