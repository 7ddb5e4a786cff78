"""The study engine on a real Ray cluster: a local Ray with 2 CPUs, and two Ray nodes on this machine
(``ray.cluster_utils.Cluster``) whose trials land on both nodes; either way the same rows as the local backend."""
import pandas as pd
import pytest

ray = pytest.importorskip("ray")

from vsim.study.engine import execute, prepare  # noqa: E402
from vsim.study.plan import BACKEND_COLUMNS  # noqa: E402
from vsim.study.spec import load_study  # noqa: E402
from pathlib import Path  # noqa: E402

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "sweep_face_ibvs.yaml"

SETTINGS = dict(grid=["controller.gains.k=0.5,1"], cli_set=["duration_s=1.0"], trials=3)


def study():
    study = load_study(SCENARIO, **SETTINGS)
    study.batch_size = 1  # a batch per trial: 6 Ray tasks to spread
    return study


def rows(outcome) -> pd.DataFrame:
    frame = pd.DataFrame(outcome.rows)
    return frame.drop(columns=[c for c in BACKEND_COLUMNS if c in frame]).sort_values("key").reset_index(drop=True)


@pytest.fixture(scope="module")
def local_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    return rows(execute(prepare(study(), out), backend="local", workers=1))


def test_a_local_ray_with_two_cpus_gives_the_local_backends_rows(tmp_path, local_rows):
    outcome = execute(prepare(study(), tmp_path / "ray"), backend="ray", workers=2)
    assert not ray.is_initialized()  # the Ray it started is shut down
    assert outcome.ran == 6 and (rows(outcome)["status"] == "ok").all()
    pd.testing.assert_frame_equal(rows(outcome), local_rows)


def test_a_two_node_cluster_runs_trials_on_both_nodes_with_the_local_backends_rows(tmp_path, local_rows):
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    try:
        cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        outcome = execute(prepare(study(), tmp_path / "cluster"), backend="ray", address=cluster.address)
    finally:
        if ray.is_initialized():
            ray.shutdown()
        cluster.shutdown()
    placed = {row["node"] for row in outcome.rows}
    assert len(placed) == 2, placed  # both nodes ran trials (a row's node: the Ray node id it ran on)
    pd.testing.assert_frame_equal(rows(outcome), local_rows)


class _FakeRay:
    """Ray's wait and get on one pending task whose get raises ``error``, with Ray's own exception classes."""

    exceptions = ray.exceptions

    def __init__(self, error):
        self.error = error

    def wait(self, refs, num_returns, timeout):
        return refs, []

    def get(self, ref):
        raise self.error


def _waited(error):
    from vsim.study.executors import RayExecutor

    executor = RayExecutor.__new__(RayExecutor)
    executor.ray, executor.pending = _FakeRay(error), {"ref": "the batch"}
    return executor.wait()


def test_a_task_that_raised_outside_its_trials_is_named_and_a_dead_local_ray_stops_the_sweep():
    """Old: a worker that could not import vsim was 'Ray task lost (RayTaskError(RaySystemError))', its error
    nowhere; a local Ray whose raylet died left every later batch lost and the sweep ended 0 with error rows."""
    from vsim.study.spec import StudyError

    (failed,) = _waited(ray.exceptions.RayTaskError("_ray_batch", "Traceback ...", ImportError("this node has no vsim")))
    assert failed.rows is None and failed.reason == "Ray task failed (ImportError: this node has no vsim)"
    (lost,) = _waited(ray.exceptions.WorkerCrashedError())
    assert lost.rows is None and lost.reason == "Ray task lost (WorkerCrashedError)"
    with pytest.raises(StudyError, match=r"^--backend ray: this machine's Ray stopped \(its raylet died\); the finished"):
        _waited(ray.exceptions.LocalRayletDiedError())

