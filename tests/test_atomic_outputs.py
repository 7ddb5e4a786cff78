"""Outputs are written to a temporary name and renamed when complete: a killed run never leaves a corrupt mp4,
an empty PNG or a partial file under the final name."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from matplotlib.figure import Figure

from vsim.run.atomic import TEMPORARY_NAME_EXTRA, atomic_output, signals_deferred, temporary_path
from vsim.run.atomic import save_figure

ROOT = Path(__file__).resolve().parent.parent
QUICKSTART = ROOT / "scenarios" / "quickstart.yaml"


def test_the_temporary_name_is_hidden_beside_the_final_one_with_its_suffix(tmp_path):
    final = tmp_path / "run.mp4"
    temporary = temporary_path(final)
    assert temporary.parent == tmp_path and temporary.name.startswith(".run.") and temporary.suffix == ".mp4"
    assert len(temporary.name) == len(final.name) + TEMPORARY_NAME_EXTRA
    assert temporary != temporary_path(final)


def test_an_ignored_signal_stays_ignored_and_does_not_hide_a_later_one():
    """SIGINT ignored (a shell's background job), then SIGTERM inside the block: the SIGTERM reaches its handler at
    the block's end (the ignored SIGINT was caught first and re-raised alone, to nothing: the SIGTERM was lost)."""
    received = []
    before = signal.signal(signal.SIGTERM, lambda signum, frame: received.append(signum))
    ignored = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with signals_deferred((signal.SIGINT, signal.SIGTERM)):
            signal.raise_signal(signal.SIGINT)
            signal.raise_signal(signal.SIGTERM)
            assert received == []  # held back inside the block
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert received == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGTERM, before)
        signal.signal(signal.SIGINT, ignored)


def test_the_final_name_appears_only_when_the_block_completes(tmp_path):
    final = tmp_path / "m.json"
    final.write_text("old")
    with atomic_output(final) as temporary:
        temporary.write_text("new")
        assert final.read_text() == "old"
    assert final.read_text() == "new" and os.listdir(tmp_path) == ["m.json"]


def test_a_failure_leaves_the_old_file_and_no_temporary(tmp_path):
    final = tmp_path / "m.json"
    final.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_output(final) as temporary:
            temporary.write_text("half")
            raise RuntimeError("killed half way")
    assert final.read_text() == "old" and os.listdir(tmp_path) == ["m.json"]


def test_a_png_is_written_under_a_temporary_name_and_renamed(tmp_path, monkeypatch):
    final = tmp_path / "pose_errors.png"
    seen = []
    original = Figure.savefig

    def watched(figure, path, **kwargs):
        seen.append((Path(path), final.exists()))
        original(figure, path, **kwargs)

    monkeypatch.setattr(Figure, "savefig", watched)
    figure = Figure()
    figure.add_subplot().plot([0, 1], [1, 0])
    save_figure(figure, final, 100)
    ((written_to, final_existed),) = seen
    assert written_to != final and written_to.parent == tmp_path and written_to.suffix == ".png" and not final_existed
    assert final.read_bytes().startswith(b"\x89PNG") and os.listdir(tmp_path) == ["pose_errors.png"]


def test_a_killed_run_leaves_no_video_under_the_final_name(tmp_path):
    """SIGKILL while ffmpeg is writing: the frames so far sit in the hidden temporary file only."""
    run = subprocess.Popen(
        [sys.executable, "-m", "vsim", "run", str(QUICKSTART), "--video", "v.mp4", "--quiet"], cwd=tmp_path,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline and run.poll() is None:
            partial = [path for path in tmp_path.glob(".v.*.tmp.mp4") if path.stat().st_size > 0]
            if partial:
                break
            time.sleep(0.02)
        else:
            pytest.fail("the run ended, or wrote nothing, before it could be killed")
        os.kill(run.pid, signal.SIGKILL)
    finally:
        run.wait(timeout=60)
    assert not (tmp_path / "v.mp4").exists()
    assert [path.name for path in tmp_path.iterdir()] == [partial[0].name]


@pytest.mark.parametrize("command", ["run", "trial"])
def test_a_signal_after_the_video_is_finished_leaves_no_output_at_all(tmp_path, monkeypatch, capsys, command):
    """Old: the video was renamed into place as the run ended, before the metrics were computed and the other
    outputs written: a Ctrl-C in between left v.mp4 alone (exit 130). Now it is renamed with them."""
    import vsim.run.runner as runner
    from vsim.cli import main

    scoring = runner.compute_metrics

    def interrupted(*args, **kwargs):  # the user's Ctrl-C, once the video is finished
        os.kill(os.getpid(), signal.SIGINT)
        return scoring(*args, **kwargs)

    monkeypatch.setattr(runner, "compute_metrics", interrupted)
    outputs = ["--video", str(tmp_path / "v.mp4"), "--metrics", str(tmp_path / "m.json"), "--quiet"]
    if command == "run":
        argv = ["run", str(QUICKSTART), "--set", "duration_s=0.3", *outputs]
    else:
        argv = ["trial", str(ROOT / "scenarios" / "sweep_face_ibvs.yaml"), "sweep_face_ibvs", "0", "--set", "duration_s=0.3", *outputs]
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as where the test runner ignores SIGINT
    try:
        assert main(argv) == 130
    finally:
        signal.signal(signal.SIGINT, previous)
    assert capsys.readouterr().err == "error: interrupted\n" and os.listdir(tmp_path) == []
    monkeypatch.setattr(runner, "compute_metrics", scoring)
    assert main(argv) == 0 and sorted(os.listdir(tmp_path)) == ["m.json", "v.mp4"]
