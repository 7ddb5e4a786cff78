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
