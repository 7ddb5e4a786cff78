"""Why a run ends: the one set of rules for the runner and the envs, over N worlds at once."""
from __future__ import annotations

from enum import IntEnum

import numpy as np

from vsim.run.metrics import HOLD_SLACK


class Termination(IntEnum):
    """How a world's run ended (RUNNING: it has not); ``label`` is the name the metrics and tables use."""

    RUNNING = 0
    CONVERGED = 1
    TIME_LIMIT = 2
    FEATURES_LOST = 3
    LEFT_SAFE_SET = 4
    DIVERGED = 5
    ERROR = 6
    INVALID_COMMAND = 7  # MuJoCo refused the command (not finite, or beyond mjMAXVAL) or stopped the world on it
    STOPPED_BY_REFEREE = 8  # a study's referee ended the run, its outcome decided (the referee's columns say why)
    TOO_FAR = 9  # the target farther than termination.max_distance (a run may come back from there: IBVS at 170 deg)

    @property
    def label(self) -> str:
        return self.name.lower()


#: The failures that end a run before its time (an env's episode is terminated on these and on converged).
FAILURES = (Termination.FEATURES_LOST, Termination.DIVERGED, Termination.TOO_FAR, Termination.INVALID_COMMAND)


class ConvergenceClock:
    """Per world, when its pose errors last entered the success tolerances (NaN while they are outside)."""

    def __init__(self, count: int, hold_s: float):
        self.hold_s = hold_s
        self.inside_since = np.full(count, np.nan)

    def reset(self, worlds: np.ndarray) -> None:
        self.inside_since[worlds] = np.nan

    def held(self, worlds: np.ndarray, time: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """(n,) this step's ``inside`` noted; True where the stretch inside has lasted ``hold_s``."""
        since = self.inside_since[worlds]
        since = np.where(inside, np.where(np.isnan(since), time, since), np.nan)
        self.inside_since[worlds] = since
        return time - since >= self.hold_s - HOLD_SLACK


def check_termination(spec, truth, position_error: np.ndarray, command, held: np.ndarray) -> np.ndarray:
    """The terminations (n,) of the step just taken in the worlds of ``truth``, RUNNING where the run goes on.

    In order: diverged (a non-finite error, a feature at or behind the pinhole's depth 0), too_far (the
    target farther than ``max_distance``), features_lost (with ``stop_on_feature_loss``, a feature not truly
    visible), stopped_by_referee (a study's referee around the controller reports ``referee_stop`` > 0.5:
    :mod:`vsim.study.face`'s guard, :mod:`vsim.study.sphere`'s referee), left_safe_set (the controller reports
    ``in_domain`` < 0.5), converged (with ``stop_on_convergence``, the pose errors held inside the tolerances:
    ``held``). The runner adds time_limit (the last control step) and, after the plant, invalid_command (a
    command MuJoCo refuses: not finite or beyond its bound 1e10, or one that made MuJoCo stop the world:
    vsim.sim.plant).
    """
    d = truth.target_in_camera.d
    distance = np.sqrt((d * d).sum(axis=1))
    in_domain, referee_stop = command.info.get("in_domain"), command.info.get("referee_stop")
    rules = [
        (~np.isfinite(position_error) | (truth.view.depth.min(axis=1) <= 0.0), Termination.DIVERGED),
        (distance > spec.max_distance, Termination.TOO_FAR),
        (~truth.view.visible.all(axis=1) if spec.stop_on_feature_loss else None, Termination.FEATURES_LOST),
        (None if referee_stop is None else referee_stop > 0.5, Termination.STOPPED_BY_REFEREE),
        (None if in_domain is None else in_domain < 0.5, Termination.LEFT_SAFE_SET),
        (held if spec.stop_on_convergence else None, Termination.CONVERGED),
    ]
    out = np.zeros(len(truth.worlds), dtype=np.int64)  # RUNNING
    for hit, termination in reversed(rules):  # the first rule that holds wins
        if hit is not None:
            out = np.where(hit, termination.value, out)
    return out
