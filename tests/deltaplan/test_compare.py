"""``deltaplan compare``: a measured point cloud in its own frame (a noisy, subsampled, shuffled,
rigidly moved copy of the planned path) is aligned back; the transform is recovered and the
deviations are at the noise level."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from shared.config import load_robot
from shared.csvio import read_table, write_table
from shared.plan_files import write_plan
from shared.points import read_points
from shared.settings import PlanSettings

from deltaplan.cli import main as cli
from deltaplan.compare import PolylineNearest, align, coarse_starts, kabsch
from deltaplan.pipeline import plan_points
from tests.conftest import REPO

NOISE = 20e-6          # laser tracker noise per coordinate [m]


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan")
    res = plan_points(read_points(str(REPO / "examples" / "pick_and_place.csv")), load_robot(),
                      PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4))
    write_plan(out, res.task, res.joint, res.report)
    return out


def _planned(plan_dir):
    t = read_table(plan_dir / "trajectory.csv")
    return np.column_stack([t.floats(c) for c in "xyz"]), t.floats("segment")


def _measure(path, rot, trans, count, rng, noise=NOISE):
    """What a tracker in another frame sees: x_tracker = rot^T (x_planned - trans) + noise."""
    pick = rng.choice(len(path), count, replace=False)
    pts = path[pick] + rng.normal(scale=noise, size=(count, 3))
    measured = (pts - trans) @ rot            # row-wise rot.T @ (p - t)
    order = rng.permutation(count)
    return measured[order], pick[order]


def test_kabsch_is_exact_and_proper():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(50, 3))
    r = Rotation.random(random_state=4).as_matrix()
    t = np.array([0.3, -1.0, 2.0])
    r2, t2 = kabsch(a, a @ r.T + t)
    assert np.allclose(r2, r, atol=1e-12) and np.allclose(t2, t, atol=1e-12)
    mirrored = a * np.array([1, 1, -1])        # no rotation gives a mirror image
    r3, _ = kabsch(a, mirrored)
    assert np.linalg.det(r3) == pytest.approx(1.0)


def test_closest_points_on_the_polyline_not_just_the_samples():
    path = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1.0, 0]])
    near = PolylineNearest(path)
    c, d, _ = near.query(np.array([[0.4, 0.2, 0.0], [1.3, 0.5, 0.0], [-1.0, 0.0, 0.0]]))
    assert np.allclose(c, [[0.4, 0, 0], [1.0, 0.5, 0], [0, 0, 0]]) and np.allclose(d, [0.2, 0.3, 1.0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_align_recovers_a_rigid_transform_of_a_noisy_subsampled_shuffled_copy(plan_dir, seed):
    path, _seg = _planned(plan_dir)
    rng = np.random.default_rng(seed)
    rot = Rotation.random(random_state=seed + 10).as_matrix()
    trans = rng.normal(scale=1.0, size=3)
    measured, pick = _measure(path, rot, trans, 1500, rng)
    a = align(path, measured)
    assert a.converged
    # the transform: every measured point lands where its true planned point is, to the noise
    true = measured @ rot.T + trans
    assert np.abs(a.apply(measured) - true).max() < 5 * NOISE
    assert math.degrees(math.acos(min(1, (np.trace(a.rotation.T @ rot) - 1) / 2))) < 0.01
    # deviations to the path at the noise level: two of three noise components are normal to
    # the path, so RMS ~ sqrt(2) * noise
    assert a.rms == pytest.approx(math.sqrt(2) * NOISE, rel=0.15)
    assert a.residuals.max() < 6 * NOISE


def test_sign_ambiguity_of_the_principal_axes_is_resolved(plan_dir):
    path, _ = _planned(plan_dir)
    rng = np.random.default_rng(7)
    starts = coarse_starts(path, path)
    assert len(starts) >= 4 and all(np.linalg.det(r) == pytest.approx(1.0) for r, _t in starts)
    # a half turn about the first principal axis maps the principal frame onto itself with two
    # signs flipped: only the sign search can find it from the centroid start
    c = path.mean(axis=0)
    w, v = np.linalg.eigh(np.cov((path - c).T))
    axis = v[:, np.argmax(w)]
    rot = Rotation.from_rotvec(math.pi * axis).as_matrix()
    measured, _ = _measure(path, rot, np.array([0.1, 0.2, 0.3]), 800, rng, noise=0.0)
    a = align(path, measured)
    assert a.rms < 1e-7


def test_compare_command_writes_the_report_with_segments_and_the_transform(plan_dir, tmp_path, capsys):
    path, seg = _planned(plan_dir)
    rng = np.random.default_rng(5)
    rot = Rotation.from_euler("zyx", [35, -8, 3], degrees=True).as_matrix()
    trans = np.array([1.2, -0.4, 1.6])
    measured, pick = _measure(path, rot, trans, 900, rng)
    mm = measured * 1000.0                           # the tracker writes mm
    mfile = tmp_path / "tracker.csv"
    write_table(mfile, ["x", "y", "z"], [mm[:, 0], mm[:, 1], mm[:, 2]])
    report = tmp_path / "report.json"
    aligned = tmp_path / "aligned.csv"
    code = cli(["compare", str(plan_dir / "trajectory.csv"), str(mfile), "-o", str(report),
                "--scale", "0.001", "--aligned", str(aligned)])
    assert code == 0
    out = capsys.readouterr().out
    assert "aligned 900 measured points to 10303 planned samples" in out and "Blend at B" in out
    rep = json.loads(report.read_text())
    assert rep["points"] == 900 and rep["icp"]["converged"]
    assert rep["rms"] == pytest.approx(math.sqrt(2) * NOISE, rel=0.2) and rep["max"] < 6 * NOISE
    assert np.allclose(rep["transform"]["R"], rot, atol=1e-4)
    assert np.allclose(rep["transform"]["t"], trans, atol=2e-4)
    names = [s["name"] for s in rep["segments"]]
    assert names == ["Line A-B", "Blend at B", "Line B-C", "Blend at C", "Line C-D"]
    assert sum(s["points"] for s in rep["segments"]) == 900
    assert max(s["max"] for s in rep["segments"]) == pytest.approx(rep["max"])
    back = read_table(aligned)
    assert len(back.rows) == 900 and back.floats("deviation").max() == pytest.approx(rep["max"])


def test_compare_command_names_a_bad_file(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n1,2\n")
    assert cli(["compare", str(bad), str(bad)]) == 2
    assert "missing column 'z'" in capsys.readouterr().err


def test_compare_warns_once_when_the_measurement_looks_like_millimetres(plan_dir, tmp_path, capsys):
    """The tracker's file in mm without --scale: one warning line on stderr naming --scale, the
    comparison runs on and its exit code is what it would be without the warning; with
    --scale 0.001 (or a file in metres far from the robot's origin) no warning."""
    path, _ = _planned(plan_dir)
    rng = np.random.default_rng(8)
    rot = Rotation.from_euler("zyx", [10, 2, -4], degrees=True).as_matrix()
    measured, _ = _measure(path, rot, np.array([40.0, -25.0, 3.0]), 300, rng)   # tracker 47 m away
    files = {}
    for unit, factor in (("m", 1.0), ("mm", 1000.0)):
        files[unit] = tmp_path / f"tracker-{unit}.csv"
        pts = measured * factor
        write_table(files[unit], ["x", "y", "z"], [pts[:, 0], pts[:, 1], pts[:, 2]])
    planned = str(plan_dir / "trajectory.csv")

    assert cli(["compare", planned, str(files["mm"])]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning: the measured points span ") and \
        "millimetres? give --scale 0.001" in err[0], err
    for argv in ([str(files["mm"]), "--scale", "0.001"], [str(files["m"])]):
        assert cli(["compare", planned, *argv]) == 0
        assert capsys.readouterr().err == "", argv


def test_the_unit_rule_looks_at_the_size_of_the_cloud_not_where_it_is():
    from deltaplan.compare import unit_warning
    path = np.column_stack([np.linspace(-0.2, 0.2, 50), np.zeros(50), np.full(50, -0.9)])
    assert unit_warning(path + 1000.0, path, 1.2) is None          # metres, far away
    assert unit_warning(path * 1000.0, path, 1.2) is not None      # millimetres
    assert unit_warning(path * 50.0, path, 1.2) is None            # a 20 m cloud: 50x, not flagged
    line = unit_warning(path * 1000.0, path, 1.2)
    assert "1000 times the planned path's 0.4 m" in line and "(1.2 m)" in line
