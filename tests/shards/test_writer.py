"""Shard writing: same content -> same bytes; nothing a reader could take for a shard after a crash."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from datagen.core.atomic import is_temporary, remove_stale_temporaries
from datagen.core.errors import OutputError
from datagen.shards.reader import SubjectRecord
from datagen.shards.writer import ShardWriter
from tests.shards.fixtures import write_shard


def test_same_content_gives_identical_bytes(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    _, first = write_shard(tmp_path / "a", "s")
    _, second = write_shard(tmp_path / "b", "s")
    assert first == second
    for name in ("s.tar", "s.index.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_an_error_while_writing_leaves_no_file(tmp_path):
    with pytest.raises(RuntimeError), ShardWriter(tmp_path, "s") as w:
        w.add_body(np.zeros((3, 3)), np.zeros((1, 3)))
        raise RuntimeError("renderer broke")
    assert list(tmp_path.iterdir()) == []


def test_unwritable_output_is_one_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OutputError, match="cannot write the shard"):
        with ShardWriter(blocker, "s"):
            pass


WRITE_FOREVER = textwrap.dedent(
    """
    import sys, numpy as np
    from datagen.core.camera import Camera
    from datagen.shards.writer import ShardView, ShardWriter
    rng = np.random.default_rng(0)
    with ShardWriter(sys.argv[1], "s") as w:
        w.add_body(np.zeros((3, 3)), np.zeros((1, 3)))
        w.write_subject({}, "x", [0.0] * 100000, [0.0] * 100000)
        for i in range(100000):
            w.add_view(ShardView(0.0, 0.0, Camera(64, 64), rng.integers(0, 256, (64, 64, 3), dtype=np.uint8),
                                 np.ones((64, 64))))
        w.finish()
    """
)


def test_kill_9_while_writing_leaves_only_a_temporary(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", WRITE_FOREVER, str(tmp_path)])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            temps = [p for p in tmp_path.iterdir() if is_temporary(p)]
            if temps and temps[0].stat().st_size > 200_000:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the writer never got going")
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    names = sorted(p.name for p in tmp_path.iterdir())
    assert all(name.startswith(".s.tar.tmp-") for name in names) and names  # no s.tar, no s.index.json
    remove_stale_temporaries(tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_disk_full_leaves_no_partial_shard(tmp_path):
    # RLIMIT_FSIZE makes writes past 300 kB fail the way a full disk does (EFBIG instead of ENOSPC).
    script = textwrap.dedent(
        """
        import resource, signal, sys
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))
        from datagen.core.errors import OutputError
        from tests.shards.fixtures import write_shard
        try:
            write_shard(__import__("pathlib").Path(sys.argv[1]), "s", views=40, size=128)
        except OutputError as e:
            print(e)
            sys.exit(3)
        """
    )
    run = subprocess.run([sys.executable, "-c", script, str(tmp_path)], capture_output=True, text=True)
    assert run.returncode == 3, run.stderr
    assert "cannot write the shard" in run.stdout and run.stdout.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_perturbed_fits_must_come_before_the_sample_sets_and_match_them(tmp_path):
    sdf = {"surface_body_sdf": np.zeros(4, np.float32)}
    with ShardWriter(tmp_path, "p") as w:
        w.add_body(np.zeros((3, 3)), np.array([[0, 1, 2]]))
        w.add_perturbed_body(np.ones((3, 3)))
        with pytest.raises(ValueError, match="body features for 1 perturbed fits, got 0"):
            w.add_sample_set({"surface_points": np.zeros((4, 3), np.float32)})
        w.add_sample_set({"surface_points": np.zeros((4, 3), np.float32)}, [sdf])
        with pytest.raises(ValueError, match="before the sample sets"):
            w.add_perturbed_body(np.ones((3, 3)))
        index = w.finish({"perturbed_fits": {"count": 5, "copies": [{"scale": 1.0}]}}, "digest")
    names = [m["name"] for m in index["members"]]
    assert names == ["p/subject.json", "p/subject.body.npz", "p/subject.body_perturbed_00.npz",
                     "p/subject.samples_000.npz", "p/subject.samples_000_perturbed_00.npz"]  # fmt: skip
    rec = SubjectRecord(tmp_path / "p.index.json")
    assert rec.num_perturbed_fits == 1  # the members written, whatever the caller's meta said
    np.testing.assert_array_equal(rec.body_vertices_of(0), np.ones((3, 3), np.float32))
    assert rec.samples(0, fit=0)["surface_body_sdf"].shape == (4,)


def test_views_must_follow_the_declared_subject_part(tmp_path):
    """subject.json (written first) declares the views; the writer refuses views it did not declare."""
    from tests.shards.fixtures import content

    views = content("v", views=2)["views"]
    with ShardWriter(tmp_path, "v") as w:
        w.add_body(np.zeros((3, 3)), np.array([[0, 1, 2]]))
        with pytest.raises(ValueError, match="write_subject before the first view"):
            w.add_view(views[0])
        w.write_subject({}, "digest", [views[0].yaw_deg, 999.0], [0.0, 0.0])
        with pytest.raises(ValueError, match="add the subject's parts before write_subject"):
            w.add_scan(np.zeros((3, 3)), np.array([[0, 1, 2]]), np.zeros((3, 3)))
        w.add_view(views[0])
        with pytest.raises(ValueError, match="not at the yaw and pitch declared"):
            w.add_view(views[1])
        with pytest.raises(ValueError, match="1 views added, write_subject declared 2"):
            w.finish()
    assert list(tmp_path.iterdir()) == []
