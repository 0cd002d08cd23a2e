"""Per-robot benchmark profiles: the numbers and shipped files every command uses for a robot.

=========  ===========  ================  ==================  =========================
robot      max nodes    effort (E1, E2)   BIT* check budget   shipped models
=========  ===========  ================  ==================  =========================
magician   200          (150, 3000)       3000                ``magician_scbf.pt``,
                                                          ``magician_ocbf.pt``,
                                                          ``magician_sil.pt``,
                                                          ``magician_srl.pt``,
                                                          ``magician_oil.pt``,
                                                          ``magician_orl.pt``
panda      500          (600, 6000)       6000                ``panda_scbf.pt``,
                                                          ``panda_ocbf.pt``,
                                                          ``panda_sil.pt``,
                                                          ``panda_srl.pt``,
                                                          ``panda_oil.pt``,
                                                          ``panda_orl.pt``
=========  ===========  ================  ==================  =========================

The node limits are the authors'. E1 is about the 55th percentile of the solved candidates'
BIT* effort in a pilot (the first 150 Panda / 1000 Magician candidates of seed 0) and E2 the
check budget; see docs/problems.md. Models live in ``cbfinc/models``, problem sets in
``cbfinc/data/problems``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING

from cbfinc.errors import InvalidInputError
from cbfinc.robots.limits import MAX_EXPLORED

if TYPE_CHECKING:
    from cbfinc.planning.problem import ProblemSet
    from cbfinc.robots.robot import Robot

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"


@dataclass(frozen=True)
class RobotProfile:
    """What the benchmarks use for one robot.

    Attributes:
        robot: the robot name.
        max_explored: RRT's exploration limit (the paper's node limit,
            :data:`cbfinc.robots.limits.MAX_EXPLORED`).
        effort_thresholds: (E1, E2) of the easy / hard split by BIT* effort [collision
            checks]: easy = effort < E1, hard = E1 <= effort <= E2.
        bitstar_max_checks: BIT*'s check budget when grading candidates (>= E2).
        models: shipped artefact files by artefact name (file names in ``models_dir``).
        models_dir: where the model files are (:data:`MODELS_DIR`; a robot folder's own).
    """

    robot: str
    max_explored: int
    effort_thresholds: tuple[int, int]
    bitstar_max_checks: int
    models: Mapping[str, str]
    models_dir: Path = MODELS_DIR

    def model_path(self, artefact: str) -> Path:
        """The shipped file of ``artefact`` (it may not exist yet: train it)."""
        if artefact not in self.models:
            raise InvalidInputError(f"artefact: must be one of {', '.join(self.models)} for "
                                    f"robot {self.robot}, got {artefact!r}")
        return self.models_dir / self.models[artefact]

    def problem_set(self, difficulty: str) -> ProblemSet:
        """The shipped ``"easy"`` or ``"hard"`` problem set."""
        from cbfinc.planning.problem import shipped_problem_set

        return shipped_problem_set(self.robot, difficulty)


PROFILES: Mapping[str, RobotProfile] = MappingProxyType({
    "magician": RobotProfile("magician", MAX_EXPLORED["magician"], (150, 3000), 3000,
                             MappingProxyType({"scbf_model": "magician_scbf.pt",
                                               "ocbf_model": "magician_ocbf.pt",
                                               "sil_model": "magician_sil.pt",
                                               "srl_model": "magician_srl.pt",
                                               "oil_model": "magician_oil.pt",
                                               "orl_model": "magician_orl.pt"})),
    "panda": RobotProfile("panda", MAX_EXPLORED["panda"], (600, 6000), 6000,
                          MappingProxyType({"scbf_model": "panda_scbf.pt",
                                            "ocbf_model": "panda_ocbf.pt",
                                            "sil_model": "panda_sil.pt",
                                            "srl_model": "panda_srl.pt",
                                            "oil_model": "panda_oil.pt",
                                            "orl_model": "panda_orl.pt"})),
})


def get_profile(robot: str | Robot) -> RobotProfile:
    """The profile of ``robot`` (a name or a :class:`~cbfinc.robots.Robot`).

    Raises:
        InvalidInputError: no profile for that robot.
    """
    name = robot if isinstance(robot, str) else robot.name
    if name not in PROFILES:
        folder = _folder_profile(name)
        if folder is not None:
            return folder
        raise InvalidInputError(f"robot: must be one of {', '.join(PROFILES)} (the robots with "
                                f"a benchmark profile), got {name!r}")
    return PROFILES[name]


def _folder_profile(name: str) -> RobotProfile | None:
    """The profile of the robot folder loaded under ``name`` in this process
    (:mod:`cbfinc.robots.folder_robot`), from its ``profile.json``; None if none was loaded."""
    from cbfinc.robots import folder_robot as fr

    found = fr.loaded_folder(name)
    if found is None:
        return None
    root, prof = found
    sets = prof.get("problem_sets") or {}
    e1, e2 = sets.get("effort_thresholds", fr.DEFAULT_EFFORT_THRESHOLDS)
    return RobotProfile(name, int(prof["planner"]["max_explored"]), (int(e1), int(e2)),
                        int(sets.get("bitstar_max_checks", fr.DEFAULT_BITSTAR_MAX_CHECKS)),
                        MappingProxyType(dict(prof.get("models") or {})), models_dir=root)
