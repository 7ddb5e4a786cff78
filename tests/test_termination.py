"""The runner's termination rules: what each names, and which wins where several hold."""
from types import SimpleNamespace

import numpy as np

from vsim.run.scenario import TerminationSpec
from vsim.run.termination import Termination, check_termination


def truth(positions, depths, visible=True):
    positions = np.asarray(positions, dtype=float)
    depths = np.asarray(depths, dtype=float)
    return SimpleNamespace(
        worlds=np.arange(len(positions)),
        target_in_camera=SimpleNamespace(d=positions),
        view=SimpleNamespace(depth=depths, visible=np.full(depths.shape, visible)),
    )


def test_too_far_names_the_distance_bound_and_diverged_a_feature_behind_the_camera():
    """A target beyond max_distance is too_far (a run may come back from there), a feature at or behind the pinhole
    or a non-finite error is diverged, and diverged wins where both hold."""
    spec = TerminationSpec(max_distance=5.0, stop_on_feature_loss=False)
    state = truth(
        [[0, 0, 1.0], [0, 0, 6.0], [0, 0, 1.0], [0, 0, 6.0], [0, 0, 1.0]],
        [[1.0, 1.0], [6.0, 6.0], [1.0, 0.0], [6.0, -1.0], [1.0, 1.0]],
    )
    position_error = np.array([0.1, 0.1, 0.1, 0.1, np.nan])
    command = SimpleNamespace(info={})
    ended = check_termination(spec, state, position_error, command, np.zeros(5, dtype=bool))
    assert [Termination(code).label for code in ended] == ["running", "too_far", "diverged", "diverged", "diverged"]
