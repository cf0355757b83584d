"""The batch's tasks: process one session with a spec; simulate one seed (and process it).

Each runs on a worker and takes paths only; its result folder is written whole or not at all
(:func:`ns1002_core.batch.engine.atomic_dir`). The folder of one session::

    <result>/                  where `ns1002 run` puts its files: <session>-out/ beside the
      <session>.results.h5     session, or OUTDIR/<session>/ with -o
      <presenter files>        the derived data, linking the input session (by absolute
      result.json              path and SHA-256), which is only read, never changed
                               written last: key, files, metrics, warnings

``key`` is the SHA-256 of the spec's text, the session file's bytes and the versions of the
plugins the spec uses (and of ns1002): ``--resume`` skips a session whose ``result.json``
holds the same key.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from pathlib import Path
from typing import Any

import attrs

from ns1002_core.batch.engine import Outcome, atomic_dir, atomic_file
from ns1002_core.session import file_sha256

log = logging.getLogger(__name__)

RESULT_FILE = "result.json"
RESULT_SCHEMA = 1


def _evaluate(session_path: Path) -> list[dict[str, Any]]:
    """Errors against /truth (moves to ns1002_core.sim.evaluate: this is the one import)."""
    from ns1002_core.sim.evaluate import evaluate_session

    return [m.as_dict() for m in evaluate_session(session_path)]


def result_key(spec_text: str, session_digest: str, versions: dict[str, str]) -> str:
    h = hashlib.sha256()
    for part in (spec_text, session_digest, json.dumps(versions, sort_keys=True)):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()


def read_result(result_dir: str | Path) -> dict[str, Any] | None:
    """The ``result.json`` of a complete result folder, or None."""
    path = Path(result_dir) / RESULT_FILE
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _absolute_calibrations(spec, session_path: Path):
    """The spec with its calibration sessions as absolute paths: ``run`` looks for them beside
    the spec and beside the session, and the results are written elsewhere."""
    from ns1002_core.pipeline import calibration_session

    cal = {name: attrs.evolve(e, session=str(calibration_session(spec, e, session_path)
                                              .resolve())) if e.session else e
           for name, e in spec.calibration.items()}
    return attrs.evolve(spec, calibration=cal)


def process_session(spec_path: str, session_path: str, result_dir: str,
                    resume: bool = False) -> dict[str, Any] | Outcome:
    """Process ``session_path`` with the spec into ``result_dir`` (see the module docstring);
    return the ``result.json`` contents, or a ``skipped`` Outcome holding them."""
    from ns1002_core.pipeline import plugin_versions, run
    from ns1002_core.spec import load_spec

    session, final = Path(session_path), Path(result_dir)
    spec = load_spec(spec_path)
    versions = plugin_versions(spec)  # what `run` stores in the results file too
    key = result_key(spec.text, file_sha256(Path(session)), versions)
    if resume:
        done = read_result(final)
        if done is not None and done.get("key") == key:
            return Outcome(session.name, "skipped", 0.0, done)
    spec = _absolute_calibrations(spec, session)
    t0 = time.perf_counter()
    with atomic_dir(final) as tmp:
        result = run(spec, session, out_dir=tmp, progress=False, keep_streams=False)
        results = result.results_path
        metrics = _evaluate(results) if _has_truth(results) else []
        record = {
            "schema_version": RESULT_SCHEMA, "key": key, "spec": str(Path(spec_path).resolve()),
            "session": str(session.resolve()), "processed": results.name,
            "plugin_versions": versions, "processing_s": time.perf_counter() - t0,
            "tracks": sorted(result.tracks), "fused": sorted(result.fused),
            "files": sorted(str(Path(f).relative_to(tmp)) for f in result.files),
            "metrics": metrics}
        (tmp / RESULT_FILE).write_text(json.dumps(record, indent=1, default=float))
    return record


def _has_truth(path: Path) -> bool:
    from ns1002_core.session import Session

    with Session.open(path) as s:
        return "truth" in s.h5


def simulate_seed(scenario: str, seed: int, session_path: str, spec_path: str | None,
                  result_dir: str | None, resume: bool = False) -> dict[str, Any] | Outcome:
    """Simulate ``scenario`` (a built-in name or a scenario file) with ``seed`` into
    ``session_path`` (written beside, then renamed); with a spec, process it like
    :func:`process_session`. Under ``resume`` an existing session is kept (the rename makes
    an existing one complete)."""
    from ns1002_core.sim.builtin import builtin_names, builtin_scenario
    from ns1002_core.sim.record import simulate
    from ns1002_core.sim.scenario import load_scenario

    out = Path(session_path)
    if not (resume and out.exists()):
        sc = builtin_scenario(scenario) if scenario in builtin_names() else load_scenario(
            Path(scenario))
        tmp = atomic_file(out)
        try:
            simulate(sc, tmp, seed=seed, overwrite=True)
            tmp.replace(out)
        finally:
            tmp.unlink(missing_ok=True)
    if spec_path is None or result_dir is None:
        return {"session": str(out.resolve()), "seed": seed, "metrics": []}
    record = process_session(spec_path, str(out), result_dir, resume)
    if isinstance(record, Outcome):
        return attrs.evolve(record, value={**record.value, "seed": seed})
    return {**record, "seed": seed}
