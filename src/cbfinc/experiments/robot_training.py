"""``cbfinc robot train``: a set-up robot folder -> a learned steer the planners use.

The stages, each skipped when its product is in the folder and complete (made with the same
settings), each product written atomically, so an interrupted run resumes where it stopped:

1. ``problems/<name>_easy.npz``, ``problems/<name>_hard.npz`` (the profile's
   ``problem_sets.folder``, ``problems`` unless it names another): the easy / hard problem
   sets, graded by BIT* effort as the shipped robots' (:mod:`.problem_sets`; the grading
   resumes from ``work/candidates.jsonl``);
2. ``work/train.npz``: the sCBF-INF training data, uniform samples + noisy LQR roll-outs in
   the paper's training scenes (:func:`cbfinc.cbf.collect.collect_dataset`; resumes from its
   shards);
3. ``work/heldout.npz``: the same from scenes of another seed, never trained on;
4. ``models/scbf.pt`` (``--pointcloud``: ``models/ocbf.pt``): the network trained with the
   paper's loss (:func:`cbfinc.cbf.train.train_cbf`), best epoch on the validation scenes;
5. ``models/scbf_eval.json``: its CBF-condition satisfaction on the held-out scenes
   (:func:`cbfinc.cbf.loss.evaluate_cbf`), keyed to the model file's hash;
6. ``profile.json`` (version 2, :mod:`cbfinc.robots.robot_profile`): the problem sets
   (``problem_sets``: folder, split, budget, seed) and the model (``models``) registered, so
   that ``cbfinc plan --robot FOLDER --planner scbf-rrt`` loads them
   (:func:`cbfinc.methods.profiles.get_profile`).

A product that exists but was made with other settings is refused (one line naming it), never
silently mixed or replaced.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import resource
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cbfinc._checks import count
from cbfinc._checks import seed as check_seed
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments.robot_clearance import check_clearance_reachable
from cbfinc.files import read_json, write_json
from cbfinc.robots.profile import PROBLEM_SET_DEFAULTS, PROFILE_VERSION, read_profile
from cbfinc.robots.robot_profile import (
    PROFILE_FILE,
    SHIPPED_ROBOTS,
    RobotProfile,
    load_profile,
    register_profile,
)

#: The seed offset of the held-out scenes: collection draws scene i from
#: ``default_rng([seed, i])``, so another seed gives scenes the training never saw.
HELD_OUT_SEED_OFFSET = 1_000_003


@dataclass(frozen=True)
class PipelineSizes:
    """How much each stage makes.

    Attributes:
        n_easy, n_hard: problems per set (the first ones by candidate index).
        scenes: training scenes of the data collection (100: the shipped models').
        samples_per_scene: uniform samples per scene (750: the shipped models').
        rollouts_per_scene: noisy LQR roll-outs per scene (8).
        heldout_scenes: scenes of the held-out evaluation data.
        epochs: training epochs (100: the shipped models').
        batch_size: samples per Adam step (256: the shipped models'; a tiny dataset needs
            smaller batches to take enough steps).
    """

    n_easy: int = 200
    n_hard: int = 200
    scenes: int = 100
    samples_per_scene: int = 750
    rollouts_per_scene: int = 8
    heldout_scenes: int = 10
    epochs: int = 100
    batch_size: int = 256

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            count(getattr(self, f.name), f.name, minimum=1)


#: ``--quick``: a smoke run (minutes), not a steer to benchmark.
QUICK_SIZES = PipelineSizes(n_easy=20, n_hard=20, scenes=12, samples_per_scene=400,
                            rollouts_per_scene=4, heldout_scenes=3, epochs=20)


@dataclass
class StageReport:
    """One stage's outcome: ``done`` (ran) or ``skipped`` (its product was complete), its
    product and one line of what it holds, and its wall and CPU time [s] (CPU includes the
    worker processes)."""

    name: str
    status: str
    product: str
    summary: str
    wall_s: float
    cpu_s: float


@dataclass
class TrainPipelineResult:
    """What :func:`train_robot` did: the stages in order, the model and its held-out
    satisfaction rates (``safe``, ``unsafe``, ``descent`` and their margins; None for an
    empty class)."""

    folder: Path
    robot: str
    stages: list[StageReport]
    model: Path
    heldout: dict[str, Any]


def _cpu_s() -> float:
    """CPU time of this process and its finished children [s]."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _same_json(a: Any, b: Any) -> bool:
    """Whether ``a`` and ``b`` are the same JSON (tuples as lists; 1 and 1.0 differ)."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _data_digest(path: Path) -> str:
    """A hash of a dataset's arrays (names, dtypes, shapes, bytes) and metadata, not of the
    file: ``np.savez`` stamps the time into the zip, so the same data collected again (a
    folder shipped without ``work/``) is a different file but the same digest."""
    from cbfinc.files import read_npz

    h = hashlib.sha256()
    for name, a in sorted(read_npz(path, "dataset").items()):
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


class _Pipeline:
    """The stages of :func:`train_robot` on one folder (module docstring)."""

    def __init__(self, folder: Path, sizes: PipelineSizes, seed: int, pointcloud: bool,
                 workers: int, progress: bool, say: Callable[[str], None]):
        from cbfinc.robots import load_robot

        self.root, self.sizes, self.seed, self.cloud = folder, sizes, seed, pointcloud
        self.workers, self.progress, self.say = workers, progress, say
        self.profile: RobotProfile = load_profile(folder)
        self.robot = load_robot(str(folder))  # registers the profile under the robot's name
        self.name = self.robot.name
        self.stages: list[StageReport] = []
        self.kind = "ocbf" if pointcloud else "scbf"

    # ------------------------------------------------------------------ bookkeeping
    def stage(self, name: str, product: Path, complete: Callable[[], str | None],
              make: Callable[[], str]) -> None:
        """Run stage ``name`` unless ``complete()`` gives the summary of a finished product."""
        n = len(self.stages) + 1
        t0, c0 = time.perf_counter(), _cpu_s()
        summary = complete()
        status = "skipped" if summary is not None else "done"
        if summary is None:
            self.say(f"[{n}/6] {name}: making {self._rel(product)}")
            summary = make()
        rep = StageReport(name, status, self._rel(product), summary,
                          time.perf_counter() - t0, _cpu_s() - c0)
        self.stages.append(rep)
        verb = ("already complete" if status == "skipped"
                else f"{rep.wall_s:.0f} s wall, {rep.cpu_s:.0f} s CPU")
        self.say(f"[{n}/6] {name}: {summary} ({verb})")

    def _rel(self, p: Path) -> str:
        return str(p.relative_to(self.root)) if p.is_relative_to(self.root) else str(p)

    def refuse(self, product: Path, what: str) -> InvalidInputError:
        return InvalidInputError(
            f"robot train: {self._rel(product)} in {self.root} was made with other settings "
            f"({what}); run with the settings that made it, or delete it to make it again")

    def executor(self):
        from cbfinc.infra.executor import ExecutorSettings

        return ExecutorSettings(workers=self.workers)

    # ------------------------------------------------------------------ 1: problem sets
    def problem_dir(self) -> str:
        """The profile's problem folder (relative to the robot folder; a profile naming none
        gets the one ``robot setup`` writes, ``problems``)."""
        return self.profile.problem_dir or PROBLEM_SET_DEFAULTS["folder"]

    def problem_paths(self) -> dict[str, Path]:
        """Where the planners look for the sets once registered
        (:meth:`RobotProfile.problem_set_path`: ``<problem folder>/<name>_<set>.npz``)."""
        return {d: (self.root / self.problem_dir() / f"{self.name}_{d}.npz").resolve()
                for d in ("easy", "hard")}

    def thresholds(self) -> tuple[int, int, int]:
        """(E1, E2, BIT*'s budget) of the profile, else the defaults ``robot setup`` writes."""
        e1, e2 = self.profile.effort_thresholds or PROBLEM_SET_DEFAULTS["effort_thresholds"]
        budget = self.profile.bitstar_max_checks or PROBLEM_SET_DEFAULTS["bitstar_max_checks"]
        return int(e1), int(e2), int(budget)

    def problems_complete(self) -> str | None:
        from cbfinc.planning.problem import load_problem_set

        paths = self.problem_paths()
        if not all(p.is_file() for p in paths.values()):
            return None
        e1, e2, _ = self.thresholds()
        want = {"easy": self.sizes.n_easy, "hard": self.sizes.n_hard}
        for d, p in paths.items():
            try:
                ps = load_problem_set(p)
            except FileFormatError:
                return None  # damaged: made again (the grading resumes from its checkpoint)
            th = ps.meta.get("effort_thresholds", {})
            made = (len(ps), ps.meta.get("base_seed"), th.get("easy_below"), th.get("hard_max"))
            if made != (want[d], self.seed, e1, e2):
                raise self.refuse(p, f"{len(ps)} problems, seed {made[1]}, effort thresholds "
                                     f"{made[2]}/{made[3]}; wanted {want[d]}, {self.seed}, "
                                     f"{e1}/{e2}")
        return f"{self.sizes.n_easy} easy + {self.sizes.n_hard} hard problems"

    def make_problems(self) -> str:
        from cbfinc.experiments.grading import GenerationSettings
        from cbfinc.experiments.problem_candidates import Thresholds
        from cbfinc.experiments.problem_sets import generate_problem_sets
        from cbfinc.planning.bitstar import BitStarSettings

        e1, e2, budget = self.thresholds()
        work = self.root / "work"
        sets = generate_problem_sets(
            # by name: the folder is registered (its workers find it: CBFINC_ROBOT_FOLDERS)
            self.name, self.sizes.n_easy, self.sizes.n_hard,
            out_dir=self.problem_paths()["easy"].parent, seed=self.seed,
            executor=self.executor(), thresholds=Thresholds(e1, e2),
            settings=GenerationSettings(self.name, bitstar=BitStarSettings(max_checks=budget)),
            checkpoint=work / "candidates.jsonl", figure=work / "problem_effort.png",
            progress=self.progress,
            command=f"cbfinc robot train {self.root} --seed {self.seed}")
        c = sets["hard"].meta["candidates"]
        return (f"{len(sets['easy'])} easy + {len(sets['hard'])} hard problems from "
                f"{c['graded']} graded candidates (effort thresholds {e1}/{e2})")

    # ------------------------------------------------------------------ 2, 3: data
    def collect_settings(self, heldout: bool):
        from cbfinc.cbf.collect import CollectSettings

        s = self.sizes
        return CollectSettings(n_scenes=s.heldout_scenes if heldout else s.scenes,
                               samples_per_scene=s.samples_per_scene,
                               rollouts_per_scene=s.rollouts_per_scene,
                               seed=self.seed + (HELD_OUT_SEED_OFFSET if heldout else 0))

    def data_path(self, heldout: bool) -> Path:
        return self.root / "work" / ("heldout.npz" if heldout else "train.npz")

    def data_complete(self, heldout: bool) -> str | None:
        from cbfinc.cbf.dataset import CbfDataset

        path = self.data_path(heldout)
        if not path.is_file():
            return None
        try:
            ds = CbfDataset.load(path)
        except FileFormatError:
            return None
        want = dataclasses.asdict(self.collect_settings(heldout))
        if not _same_json(ds.meta.get("collect_settings"), want) \
                or ds.meta.get("robot") != self.name:
            raise self.refuse(path, f"robot {ds.meta.get('robot')!r}, "
                                    f"{ds.meta.get('collect_settings')}")
        return self._data_summary(ds, want["n_scenes"])

    @staticmethod
    def _data_summary(ds, n_scenes: int) -> str:
        counts = ds.class_counts()
        total = max(1, sum(counts.values()))
        share = ", ".join(f"{k} {100 * v / total:.1f} %" for k, v in counts.items())
        return f"{len(ds)} samples from {n_scenes} scenes ({share})"

    def make_data(self, heldout: bool) -> str:
        from cbfinc.cbf.collect import collect_dataset

        settings = self.collect_settings(heldout)
        ds = collect_dataset(str(self.root), settings, self.data_path(heldout),
                             executor=self.executor(), progress=self.progress)
        return self._data_summary(ds, settings.n_scenes)

    # ------------------------------------------------------------------ 4: training
    def model_path(self) -> Path:
        return self.root / "models" / f"{self.kind}.pt"

    def train_settings(self):
        from cbfinc.cbf.train import TrainSettings

        return TrainSettings(epochs=self.sizes.epochs, batch_size=self.sizes.batch_size,
                             seed=self.seed, num_threads=1)

    def inputs(self):
        from cbfinc.cbf.inputs import CloudInputs, StateInputs

        return CloudInputs() if self.cloud else StateInputs(self.train_settings().hidden)

    def model_complete(self) -> str | None:
        from cbfinc.cbf.checkpoint import load_checkpoint

        path = self.model_path()
        if not path.is_file():
            return None
        try:
            loaded = load_checkpoint(path, expected_robot=self.name, robot=self.robot)
        except FileFormatError:
            return None
        meta = loaded.meta
        info = meta.get("train") or {}
        if not _same_json(meta.get("settings"), self.train_settings().to_dict()) or info.get(
                "train_data_digest") != _data_digest(self.data_path(False)):
            raise self.refuse(path, "training settings or training data")
        return self._model_summary(info)

    @staticmethod
    def _model_summary(info: dict[str, Any]) -> str:
        return (f"best epoch {info.get('best_epoch')} of {info.get('epochs_run')}, "
                f"{info.get('n_train')} training / {info.get('n_val')} validation samples")

    def make_model(self) -> str:
        from cbfinc.cbf.checkpoint import save_checkpoint
        from cbfinc.cbf.dataset import CbfDataset
        from cbfinc.cbf.train import train_cbf

        settings = self.train_settings()
        ds = CbfDataset.load(self.data_path(False))
        result = train_cbf(ds, self.robot, self.inputs(), settings,
                           log_dir=self.root / "work" / f"{self.kind}_training",
                           progress=self.progress)
        info = {**result.summary(), "train_data_digest": _data_digest(self.data_path(False))}
        save_checkpoint(self.model_path(), result.model, robot_name=self.name,
                        n_dof=self.robot.n_dof, settings_dict=settings.to_dict(),
                        train_info=info, inputs=result.inputs)
        return self._model_summary(info)

    # ------------------------------------------------------------------ 5: held-out rates
    def eval_path(self) -> Path:
        return self.root / "models" / f"{self.kind}_eval.json"

    def eval_complete(self) -> str | None:
        path = self.eval_path()
        if not path.is_file():
            return None
        try:
            rec = read_json(path, "held-out evaluation")
        except FileFormatError:
            return None
        if not isinstance(rec, dict) or rec.get("model_sha256") != _sha256(self.model_path()) \
                or rec.get("heldout_digest") != _data_digest(self.data_path(True)):
            return None  # of another model or data: evaluated again (cheap)
        return _rates_line(rec["rates"], rec["n_samples"], rec["scenes"])

    def make_eval(self) -> str:
        from cbfinc.cbf.checkpoint import load_checkpoint
        from cbfinc.cbf.dataset import CbfDataset
        from cbfinc.cbf.loss import evaluate_cbf

        loaded = load_checkpoint(self.model_path(), expected_robot=self.name, robot=self.robot)
        ds = CbfDataset.load(self.data_path(True))
        settings = self.train_settings()
        batch = loaded.inputs.batch(ds, self.robot, progress=False)
        _, rates = evaluate_cbf(loaded.torch_model, batch, self.robot.u_max, settings.loss)
        clean = {k: None if math.isnan(v) else float(v) for k, v in rates.items()}
        rec = {"model": self._rel(self.model_path()),
               "model_sha256": _sha256(self.model_path()),
               "heldout": self._rel(self.data_path(True)),
               "heldout_digest": _data_digest(self.data_path(True)),
               "scenes": self.sizes.heldout_scenes, "n_samples": len(ds), "rates": clean,
               "alpha_h": settings.loss.alpha_h, "u_max_scale": settings.loss.u_max_scale}
        write_json(self.eval_path(), rec, name="held-out evaluation")
        return _rates_line(clean, len(ds), self.sizes.heldout_scenes)

    # ------------------------------------------------------------------ 6: registration
    def registered(self) -> dict[str, Any]:
        """The profile (version 2) with the problem sets and the model registered: the
        problem folder, split, budget and seed in ``problem_sets`` (its other keys kept), the
        model under ``<kind>_model`` in ``models``."""
        e1, e2, budget = self.thresholds()
        prof = dict(read_profile(self.root / PROFILE_FILE))
        prof["version"] = max(int(prof["version"]), PROFILE_VERSION)
        prof["problem_sets"] = {**(prof.get("problem_sets") or {}), "folder": self.problem_dir(),
                                "effort_thresholds": [e1, e2], "bitstar_max_checks": budget,
                                "seed": self.seed}
        prof["models"] = {**(prof.get("models") or {}),
                          f"{self.kind}_model": self._rel(self.model_path())}
        return prof

    def registration_complete(self) -> str | None:
        have = read_profile(self.root / PROFILE_FILE)
        if not _same_json(have, self.registered()):
            return None
        return self._registration_line()

    def register(self) -> str:
        write_json(self.root / PROFILE_FILE, self.registered(), name="profile")
        # the registry holds the profile read at the start: the new one replaces it, so that
        # get_profile / shipped_problem_set find the model and sets in this process too
        self.profile = register_profile(load_profile(self.root))
        return self._registration_line()

    def _registration_line(self) -> str:
        return (f"profile.json names models/{self.kind}.pt ({self.kind}_model) and the "
                "easy/hard sets")


def _rates_line(rates: dict[str, Any], n: int, scenes: int) -> str:
    def pct(k: str) -> str:
        v = rates.get(k)
        return "n/a" if v is None else f"{100 * v:.2f} %"

    return (f"CBF conditions on {n} held-out samples of {scenes} unseen scenes: safe "
            f"{pct('safe')}, unsafe {pct('unsafe')}, descent {pct('descent')}")


def train_robot(folder: str | os.PathLike, *, sizes: PipelineSizes | None = None,
                seed: int = 0, pointcloud: bool = False, workers: int = 2,
                progress: bool = True,
                say: Callable[[str], None] = print) -> TrainPipelineResult:
    """Make the problem sets, data and learned steer of the robot folder ``folder``
    (module docstring), skipping each stage whose product is complete.

    Args:
        folder: a folder written by ``cbfinc robot setup``.
        sizes: what each stage makes (default :class:`PipelineSizes`).
        seed: the problem sets' base seed, the collection's (held-out: plus
            :data:`HELD_OUT_SEED_OFFSET`) and the training's.
        pointcloud: train oCBF-INF (the point-cloud barrier) instead of sCBF-INF.
        workers: processes grading candidates and collecting scenes (1: in this process).
        progress: progress bars.
        say: where the one-line stage reports go.

    Raises:
        InvalidInputError: ``folder`` is not a robot folder, a product was made with other
            settings, or the collected data are degenerate (nothing of that stage written).
    """
    root = Path(folder).absolute()
    if not (root / PROFILE_FILE).is_file():
        raise InvalidInputError(f"robot train: {folder} is not a robot folder (no "
                                f"{PROFILE_FILE}); make one with `cbfinc robot setup ARM.urdf`")
    name = load_profile(root).name  # a bad profile: its one line, before any work
    if name in SHIPPED_ROBOTS:
        raise InvalidInputError(f"robot train: {folder} is the shipped robot {name!r}, trained "
                                "already; copy the folder and give it another name to retrain")
    check_seed(seed)
    count(workers, "workers")
    from cbfinc.experiments.grading import GenerationSettings

    p = _Pipeline(root, sizes or PipelineSizes(), seed, pointcloud, workers, progress, say)
    # refused in seconds, not after minutes of candidates without a safe start
    check_clearance_reachable(p.robot, GenerationSettings(str(root)).clearance, seed)
    p.stage("problem sets", p.problem_paths()["hard"], p.problems_complete, p.make_problems)
    for heldout, name in ((False, "training data"), (True, "held-out data")):
        p.stage(name, p.data_path(heldout), functools.partial(p.data_complete, heldout),
                functools.partial(p.make_data, heldout))
    p.stage(f"{p.kind.upper()}-INF training", p.model_path(), p.model_complete, p.make_model)
    p.stage("held-out satisfaction", p.eval_path(), p.eval_complete, p.make_eval)
    p.stage("registration", root / PROFILE_FILE, p.registration_complete, p.register)
    heldout = read_json(p.eval_path(), "held-out evaluation")
    return TrainPipelineResult(root, p.name, p.stages, p.model_path(), heldout)
