"""Running an amortised track: the method records (one per method and seed index, written atomically once all
its pieces are back), resumed on rerun, fed to the shared worker pool stage by stage."""

from __future__ import annotations

import json
import pathlib
import sys
import time
import traceback

import numpy as np

from qcar_gym.utils.fileio import atomic_write_text

from experiments.config.amortised import AmortisedSpec
from experiments.config.single import ExperimentConfig
from experiments.infra.pool import iter_local
from experiments.infra.seeds import fingerprint
from experiments.tracks.amortised.held_out import HeldOutSet, held_out_definition, held_out_rounds, method_definition
from experiments.tracks.amortised.pieces import (PIECE_ORDER, Piece, dataset_curve, execute_piece, method_pieces,
                                                 per_condition_curve, piece_failure)


def track_dir(out: str | pathlib.Path, spec: AmortisedSpec) -> pathlib.Path:
    """``<out>/amortised/<name>``."""
    return pathlib.Path(out) / "amortised" / spec.name


def method_path(out: str | pathlib.Path, spec: AmortisedSpec, method: str, index: int) -> pathlib.Path:
    return track_dir(out, spec) / method / f"seed-{index:03d}.json"


def finish_method(test: HeldOutSet, spec: AmortisedSpec, method: str, index: int, master_seed: int,
                  out: str | pathlib.Path, pieces: list[Piece], results: dict[int, dict]) -> dict:
    """Assemble one method run from its pieces' results (by ``part``) and write its file (atomically); a failed
    piece fails the method (its error and traceback are recorded)."""
    definition = method_definition(spec, method, index, master_seed)
    rec: dict = {"fingerprint": fingerprint(definition), "definition": definition, "error": None}
    t0 = time.process_time()
    ordered = [results[p.part] for p in sorted(pieces, key=lambda p: p.part)]
    bad = next((r for r in ordered if r["error"] is not None), None)
    try:
        if bad is not None:
            rec["error"], rec["traceback"] = bad["error"], bad.get("traceback")
        elif method == "rl":
            rec.update(curve=ordered[0]["curve"], designs=ordered[0]["designs"])
        elif method in ("dataset", "dataset-idw"):
            train = [p.condition for p in sorted(pieces, key=lambda p: p.part)]
            curve, X, extra = dataset_curve(test, spec, train, ordered, idw=method == "dataset-idw")
            rec.update(curve=curve, designs=np.asarray(X).tolist(), **extra)
        else:
            curve, X = per_condition_curve(test, spec.budget // len(test), ordered)
            rec.update(curve=curve, designs=np.asarray(X).tolist())
    except Exception as exc:  # noqa: BLE001 - recorded, the sweep goes on
        rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["traceback"] = traceback.format_exc()
    # CPU time of the method: its pieces (in whichever process ran them) and the assembly here
    rec["cpu_s"] = sum(r["cpu_s"] for r in ordered) + time.process_time() - t0
    atomic_write_text(method_path(out, spec, method, index), json.dumps(rec, indent=1))
    return rec


def run_method(test: HeldOutSet, spec: AmortisedSpec, method: str, index: int, master_seed: int,
               out: str | pathlib.Path) -> dict:
    """Run one method for one seed index in this process and write its file; a failure is recorded, not raised."""
    pieces = method_pieces(test, spec, method, index, master_seed)
    return finish_method(test, spec, method, index, master_seed, out, pieces,
                         {p.part: execute_piece(p) for p in pieces})


def read_method(out, spec: AmortisedSpec, method: str, index: int, master_seed: int) -> dict | None:
    """The method's record when it exists and matches its definition, else ``None``."""
    p = method_path(out, spec, method, index)
    try:
        rec = json.loads(p.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    return rec if rec.get("fingerprint") == fingerprint(method_definition(spec, method, index, master_seed)) else None


def _saved_test_set(spec: AmortisedSpec, master_seed: int, out) -> HeldOutSet | None:
    """The track's saved test set when its definition matches (so a resumed track does not solve it again)."""
    try:
        data = json.loads((track_dir(out, spec) / "test_set.json").read_text())
        if data.get("fingerprint") != fingerprint(held_out_definition(spec, master_seed)):
            return None
        return HeldOutSet(spec, saved=data)
    except (FileNotFoundError, json.JSONDecodeError, KeyError, TypeError, ValueError):
        return None


class _Track:
    """One track's pending work fed to the pool in stages: the test set's rounds of candidate solves (unless a
    saved test set is reused), then every piece of the pending methods; each method's file is written as soon
    as its last piece is back."""

    def __init__(self, spec: AmortisedSpec, master_seed: int, out: pathlib.Path, pending: list, progress: bool):
        self.spec, self.master_seed, self.out, self.pending, self.progress = spec, master_seed, out, pending, progress
        self.test = _saved_test_set(spec, master_seed, out)
        self.rounds = None if self.test is not None else held_out_rounds(spec, master_seed)
        self.batch: list[dict] | None = None  # the round being solved
        self.solved: dict[int, dict] = {}
        self.plan: dict[tuple[str, int], list[Piece]] | None = None
        self.results: dict[tuple[str, int], dict[int, dict]] = {}
        self._objective = HeldOutSet.objective_of(spec)

    def feed(self) -> list[Piece]:
        """The next stage's pieces once the current one is complete (``[]`` while results are outstanding)."""
        if self.test is None:
            if self.batch is None:  # the first round
                self.batch = next(self.rounds)
            elif len(self.solved) < len(self.batch):
                return []
            else:  # a round is complete: its results decide the next round, or the test set is done
                try:
                    self.batch = self.rounds.send([self.solved[j] for j in range(len(self.batch))])
                except StopIteration as stop:
                    self._held_out(*stop.value)
                    return self.feed()
            self.solved = {}
            return [Piece("solve", self.spec, "", -1, j, 0, self._objective, condition=c)
                    for j, c in enumerate(self.batch)]
        if self.plan is None:
            self.plan = {(m, k): method_pieces(self.test, self.spec, m, k, self.master_seed) for m, k in self.pending}
            self.results = {key: {} for key in self.plan}
            return sorted((p for ps in self.plan.values() for p in ps), key=lambda p: PIECE_ORDER.get(p.kind, 9))
        return []

    def _held_out(self, conditions: list, optima: list) -> None:
        self.test = HeldOutSet(self.spec, conditions=conditions, optima=optima)
        saved = {**self.test.to_dict(), "definition": held_out_definition(self.spec, self.master_seed)}
        saved["fingerprint"] = fingerprint(saved["definition"])
        atomic_write_text(track_dir(self.out, self.spec) / "test_set.json", json.dumps(saved, indent=1))

    def take(self, piece: Piece, res: dict) -> None:
        """One piece's result."""
        if piece.index < 0:  # a test-set candidate
            if res["error"] is not None:  # the track cannot go on without its test set
                raise RuntimeError(f"amortised {self.spec.name!r}: the reference optimum of test-set candidate "
                                   f"{piece.condition} failed: {res['error']}\n{res.get('traceback', '')}")
            self.solved[piece.part] = res
            return
        key = (piece.method, piece.index)
        self.results[key][piece.part] = res
        if len(self.results[key]) == len(self.plan[key]):
            rec = finish_method(self.test, self.spec, *key, self.master_seed, self.out, self.plan[key],
                                self.results[key])
            if self.progress:
                print(f"  {key[0]} seed {key[1]}: {'failed: ' + rec['error'] if rec['error'] else 'done'} "
                      f"({rec['cpu_s']:.1f} s CPU)", file=sys.stderr)


def run_amortised(config: ExperimentConfig, *, progress: bool = True, jobs: int = 1) -> int:
    """Run every unfinished (track, method, seed index) of ``config.amortised``; returns the number of failures
    in the final records.

    The independent pieces (:class:`Piece`: the test set's reference solves, a round of candidates at a time;
    then every per-condition optimiser run, every dataset baseline's reference solve and every ``rl`` run of the
    pending methods) run on ``jobs`` spawned worker processes, the main sweep's pool
    (:func:`experiments.infra.pool.iter_local`, one pool per track fed stage by stage); a method's file is written
    as soon as its last piece is back. Every piece has its own seed and the files are assembled in a fixed
    order, so they are the same for any ``jobs``. On Ctrl-C / SIGTERM the running pieces are ended and the
    methods already written are kept (a rerun resumes from them, and reuses the saved test set when its
    definition matches).
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    out = pathlib.Path(config.out)
    failed = 0
    for spec in config.amortised:
        pending = [(m, k) for m in spec.methods for k in range(spec.seeds)
                   if (r := read_method(config.out, spec, m, k, config.master_seed)) is None or r["error"]]
        if progress:
            print(f"qcar bench: amortised track {spec.name!r}: {len(pending)} method run(s) to do", file=sys.stderr)
        if pending:
            track = _Track(spec, config.master_seed, out, pending, progress)
            it = iter_local([], out, jobs, execute_piece, piece_failure, feed=track.feed)
            try:
                for piece, res in it:
                    track.take(piece, res)
            finally:  # also after Ctrl-C / SIGTERM: end the workers; the methods written so far are kept
                it.close()
        failed += sum(1 for m in spec.methods for k in range(spec.seeds)
                      if (r := read_method(config.out, spec, m, k, config.master_seed)) is None or r["error"])
    return failed


__all__ = ["finish_method", "method_path", "read_method", "run_amortised", "run_method",
           "track_dir"]
