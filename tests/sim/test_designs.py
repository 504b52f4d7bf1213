"""Tests of bricklax.sim.designs: sampling, wall geometry, NumPy/JAX agreement, JSON and the CLI."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad

from bricklax.sim import cell
from bricklax.sim import designs as D
from bricklax.sim.designs import plots
from bricklax.sim.rotations import quat_from_yaw

REPO = Path(__file__).resolve().parents[2]
N, C = cell.BRICKS_PER_COURSE, cell.COURSES


def corner_designs() -> list[D.Design]:
    """Every corner of both templates' parameter boxes."""
    out = []
    for values in itertools.product(*(D.RANGES[k] for k in D.LINEAR_PARAMS)):
        out.append(D.Design("linear", *values))
    for values in itertools.product(*(D.RANGES[k] for k in D.PARAM_NAMES)):
        out.append(D.Design("curvilinear", *values))
    return out


def frame(design: D.Design):
    a = np.radians(design.angle)
    return (
        np.array([design.start, 0.0]),
        np.array([-np.sin(a), np.cos(a)]),
        np.array([np.cos(a), np.sin(a)]),
    )


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def overlapping_pairs(pos: np.ndarray, quat: np.ndarray, tol: float = 1e-6) -> list:
    """Pairs of bricks whose oriented boxes overlap by more than tol (3-D separating axes)."""
    rot = quat_to_mat(quat)  # columns are the box axes
    i, j = np.triu_indices(len(pos), 1)
    ra, rb = rot[i], rot[j]
    crosses = np.cross(ra[:, :, :, None], rb[:, :, None, :], axis=1).reshape(len(i), 3, 9)
    axes = np.concatenate([ra, rb, crosses], axis=2)  # (pairs, 3, 15)
    norm = np.linalg.norm(axes, axis=1)
    valid = norm > 1e-9  # parallel edges give no cross-product axis
    axes = axes / np.where(valid, norm, 1.0)[:, None, :]
    half = cell.BRICK_HALF
    radius_a = np.einsum("pka,k->pa", np.abs(np.einsum("pjk,pja->pka", ra, axes)), half)
    radius_b = np.einsum("pka,k->pa", np.abs(np.einsum("pjk,pja->pka", rb, axes)), half)
    distance = np.abs(np.einsum("pj,pja->pa", pos[j] - pos[i], axes))
    separated = valid & (distance >= radius_a + radius_b - tol)
    hit = ~separated.any(axis=1)
    return list(zip(i[hit], j[hit], strict=True))


def plan_clearance(pos: np.ndarray, yaw: np.ndarray, a: int, b: int) -> float:
    """Floor-plan distance between two disjoint bricks (vertex-to-rectangle, both ways)."""
    corners = plots.brick_corners(pos, yaw)
    best = np.inf
    for p, q in ((a, b), (b, a)):
        c, s = np.cos(yaw[q]), np.sin(yaw[q])
        local = (corners[p] - pos[q, :2]) @ np.array([[c, -s], [s, c]])
        outside = np.maximum(np.abs(local) - cell.BRICK_HALF[:2], 0.0)
        best = min(best, float(np.linalg.norm(outside, axis=1).min()))
    return best


# --- Sampling -------------------------------------------------------------------------------
@pytest.mark.parametrize("template", D.TEMPLATES)
def test_latin_hypercube_one_sample_per_stratum(template):
    n = 37
    designs = D.sample_designs(n, seed=3, template=template, reachable=None).designs
    assert len(designs) == n and all(d.template == template for d in designs)
    fields = D.LINEAR_PARAMS if template == "linear" else D.PARAM_NAMES
    for field in fields:
        lo, hi = D.RANGES[field]
        values = np.array([getattr(d, field) for d in designs])
        strata = np.floor((values - lo) / (hi - lo) * n).astype(int)
        assert sorted(strata) == list(range(n)), field
    if template == "linear":
        assert all(d.amplitude == 0.0 and d.wave == 0.0 for d in designs)


def test_both_templates_alternate_with_the_odd_one_curvilinear():
    designs = D.sample_designs(7, seed=1).designs
    assert [d.template for d in designs] == ["linear", "curvilinear"] * 3 + ["curvilinear"]


def test_same_seed_same_designs():
    assert D.sample_designs(20, seed=4) == D.sample_designs(20, seed=4)
    assert D.sample_designs(20, seed=4).designs != D.sample_designs(20, seed=5).designs


def test_training_pool_and_unseen_split_share_no_design():
    train = D.training_pool().designs
    unseen = D.unseen_split(200).designs
    assert len(train) == 200 and len(unseen) == 200
    p_train = np.array([d.params for d in train])
    for d in unseen:
        assert np.abs(p_train - d.params).max(axis=1).min() > 1e-9


def test_excluded_designs_are_redrawn_and_counted():
    first = D.sample_designs(10, seed=8, template="curvilinear").designs
    again = D.sample_designs(10, seed=8, template="curvilinear", exclude=first)
    assert again.rejected >= 10  # the same stream redraws the same hypercube first
    assert not set(again.designs) & set(first)


def test_rejections_are_counted():
    calls = []

    def near_only(design):
        calls.append(design.start < 0.85)
        return calls[-1]

    sample = D.sample_designs(40, seed=2, reachable=near_only)
    assert len(sample.designs) == 40 and all(d.start < 0.85 for d in sample.designs)
    assert sample.rejected == calls.count(False) > 0
    with pytest.raises(RuntimeError, match="passed the reachable predicate"):
        D.sample_designs(3, seed=0, reachable=lambda d: False, max_rounds=4)


def test_every_design_in_range_is_geometrically_reachable():
    reach = np.array([D.reach_extents(d) for d in corner_designs()])
    assert reach[:, 0].min() >= D.REACH_MIN and reach[:, 1].max() < 1.55
    assert reach[:, 2].max() < D.WRIST_REACH
    assert all(D.reachable(d) for d in corner_designs())
    assert D.training_pool().rejected == 0


# --- Geometry -------------------------------------------------------------------------------
def test_linear_walls_are_straight_at_the_design_angle():
    for design in D.sample_designs(30, seed=6, template="linear").designs + tuple(
        d for d in corner_designs() if d.template == "linear"
    ):
        pos, quat = D.brick_targets(design)
        xy = pos[:N, :2]
        centred = xy - xy.mean(axis=0)
        _, sv, vt = np.linalg.svd(centred)
        assert sv[1] < 1e-9  # residual of the line fit
        direction = vt[0] * np.sign(vt[0] @ (xy[-1] - xy[0]))
        assert np.degrees(np.arctan2(-direction[0], direction[1])) == pytest.approx(
            design.angle, abs=1e-9
        )
        np.testing.assert_allclose(xy.mean(axis=0), [design.start, 0.0], atol=1e-12)
        yaw = 2 * np.arctan2(quat[:, 3], quat[:, 0])
        np.testing.assert_allclose(np.cos(yaw - np.arctan2(direction[1], direction[0])), 1.0)


def test_curvilinear_walls_follow_the_sine_by_arc_length():
    designs = D.sample_designs(20, seed=7, template="curvilinear").designs
    for design in designs + tuple(d for d in corner_designs() if d.template == "curvilinear"):
        pos, quat = D.brick_targets(design)
        anchor, d, n = frame(design)
        u, lateral = (pos[:, :2] - anchor) @ d, (pos[:, :2] - anchor) @ n
        k = 2 * np.pi * design.wave / D.NOMINAL_SPAN
        np.testing.assert_allclose(lateral, design.amplitude * np.sin(k * u), atol=1e-9)

        def speed(x, amp=design.amplitude, k=k):
            return np.hypot(1.0, amp * k * np.cos(k * x))

        arc = np.array([quad(speed, 0.0, x, epsabs=1e-12)[0] for x in u])
        pitch = cell.BRICK_SIZE[0] + design.spacing
        expected = (np.tile(np.arange(N), C) - (N - 1) / 2) * pitch
        expected += np.repeat(np.arange(C) % 2, N) * pitch / 4
        np.testing.assert_allclose(arc, expected, atol=1e-6)
        tangent = d[None] + (design.amplitude * k * np.cos(k * u))[:, None] * n[None]
        yaw = 2 * np.arctan2(quat[:, 3], quat[:, 0])
        np.testing.assert_allclose(np.cos(yaw - np.arctan2(tangent[:, 1], tangent[:, 0])), 1.0)
        np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0)
        assert np.all(quat[:, 1:3] == 0.0)  # yaw only


def test_courses_stack_59_mm_apart_with_quarter_pitch_offset():
    design = D.Design("linear", 0.8, 10.0, 0.02)
    pos, _ = D.brick_targets(design)
    z = pos[:, 2].reshape(C, N)
    np.testing.assert_allclose(z, (0.0295 + 0.059 * np.arange(C))[:, None] * np.ones(N))
    anchor, d, _ = frame(design)
    u = ((pos[:, :2] - anchor) @ d).reshape(C, N)
    pitch = 0.230 + design.spacing
    np.testing.assert_allclose(u[1] - u[0], pitch / 4, atol=1e-12)
    np.testing.assert_allclose(u[2], u[0], atol=1e-12)
    np.testing.assert_allclose(np.diff(u, axis=1), pitch, atol=1e-12)


def test_no_bricks_overlap_and_gaps_equal_spacing():
    designs = corner_designs() + list(D.sample_designs(60, seed=5).designs)
    min_clearance = np.inf
    for design in designs:
        pos, quat = D.brick_targets(design)
        assert overlapping_pairs(pos, quat) == [], design
        yaw = D.brick_yaws(design)
        axis = np.stack([np.cos(yaw), np.sin(yaw)], -1)
        for c in range(C):
            b = np.arange(c * N, (c + 1) * N)
            end = pos[b[:-1], :2] + cell.BRICK_HALF[0] * axis[b[:-1]]
            begin = pos[b[1:], :2] - cell.BRICK_HALF[0] * axis[b[1:]]
            gaps = np.linalg.norm(begin - end, axis=1)
            np.testing.assert_allclose(gaps, design.spacing, atol=1e-3)
            for a in b[:-1]:
                min_clearance = min(min_clearance, plan_clearance(pos, yaw, a, a + 1))
    assert min_clearance > 1e-3  # the tightest corner: spacing 12 mm at curvature 0.76 1/m


def test_curvature_beyond_the_bound_would_overlap():
    assert max(D.max_curvature(d) for d in corner_designs()) == pytest.approx(0.758, abs=1e-3)
    bound = D.RANGES["spacing"][0] / (cell.BRICK_HALF[1] * (0.230 + D.RANGES["spacing"][0]))
    assert bound == pytest.approx(0.878, abs=1e-3)
    # Raw parameters outside the design space: amplitude 0.2 m puts curvature at 1.26 1/m.
    pos, yaw = D.brick_layout(np.array([0.85, 0.0, 0.012, 0.2, 0.6]))
    assert overlapping_pairs(pos, quat_from_yaw(yaw, np)) != []


def test_numpy_and_jax_targets_agree_and_vmap():
    designs = D.sample_designs(16, seed=9).designs
    params = np.array([d.params for d in designs])
    with jax.enable_x64(True):
        pos, quat = jax.jit(jax.vmap(D.brick_targets_jax))(jnp.asarray(params))
        assert pos.shape == (16, cell.N_WALL_BRICKS, 3) and quat.shape == (
            16,
            cell.N_WALL_BRICKS,
            4,
        )
        assert pos.dtype == jnp.float64
        for k, design in enumerate(designs):
            p_np, q_np = D.brick_targets(design)
            np.testing.assert_allclose(np.asarray(pos[k]), p_np, atol=1e-6, rtol=0)
            np.testing.assert_allclose(np.asarray(quat[k]), q_np, atol=1e-6, rtol=0)
    pos32, _ = jax.vmap(D.brick_targets_jax)(jnp.asarray(params, jnp.float32))
    np.testing.assert_allclose(np.asarray(pos32[0]), D.brick_targets(designs[0])[0], atol=2e-5)


# --- Params, validation, JSON ---------------------------------------------------------------
def test_params_order_and_normalisation():
    design = D.Design("curvilinear", 0.95, -25.0, 0.021, 0.12, 0.25)
    np.testing.assert_array_equal(design.params, [0.95, -25.0, 0.021, 0.12, 0.25])
    np.testing.assert_allclose(
        D.normalize_params(design.params), [1, -1, 0, 1, 2 * 0.25 / 0.6 - 1], atol=1e-12
    )
    linear = D.Design("linear", 0.75, 25.0, 0.012)
    np.testing.assert_allclose(D.normalize_params(linear.params), [-1, 1, -1, -1, -1])
    batch = np.array([d.params for d in D.sample_designs(50, seed=0).designs])
    normed = D.normalize_params(batch)
    assert normed.shape == (50, 5) and np.all(np.abs(normed) <= 1.0)
    np.testing.assert_allclose(D.denormalize_params(normed), batch, atol=1e-12)
    assert isinstance(D.normalize_params(jnp.asarray(batch)), jax.Array)
    assert D.Design.from_params(design.params) == design
    assert D.Design.from_params(linear.params).template == "linear"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"angle": 31.0}, r"design\.angle = 31\.0 deg is outside \[-25, 25\]"),
        ({"start": 0.5}, r"design\.start = 0\.5 m is outside \[0\.75, 0\.95\]"),
        ({"spacing": 0.05}, r"design\.spacing = 0\.05 m is outside \[0\.012, 0\.03\]"),
        ({"amplitude": 0.2}, r"design\.amplitude = 0\.2 m is outside \[0\.03, 0\.12\]"),
        ({"wave": 0.1}, r"design\.wave = 0\.1 is outside \[0\.25, 0\.6\]"),
        ({"wave": float("nan")}, r"design\.wave is NaN"),
        ({"start": "0.8"}, r"design\.start = '0\.8' is not a number \(str\)"),
        ({"spacing": True}, r"design\.spacing = True is not a number \(bool\)"),
        ({"template": "spiral"}, r"design\.template = 'spiral' is not one of"),
    ],
)
def test_validation_names_field_value_and_range(kwargs, message):
    base = {
        "template": "curvilinear",
        "start": 0.8,
        "angle": 0.0,
        "spacing": 0.02,
        "amplitude": 0.05,
        "wave": 0.4,
    }
    with pytest.raises(ValueError, match=message):
        D.Design(**(base | kwargs))


def test_linear_walls_must_have_zero_amplitude_and_wave():
    with pytest.raises(ValueError, match=r"design\.amplitude = 0\.05 must be 0 for a linear wall"):
        D.Design("linear", 0.8, 0.0, 0.02, amplitude=0.05)
    assert D.Design("linear", 0.8, 0, 0.02).angle == 0.0  # ints are accepted as floats


def test_json_round_trip(tmp_path):
    designs = list(D.sample_designs(9, seed=11).designs)
    path = tmp_path / "designs.json"
    D.save_designs(path, designs)
    entries = json.loads(path.read_text())
    assert list(entries[0]) == ["template", "start", "angle", "spacing", "amplitude", "wave"]
    assert D.load_designs(path) == designs


GOOD = {
    "template": "linear",
    "start": 0.8,
    "angle": 5.0,
    "spacing": 0.02,
    "amplitude": 0,
    "wave": 0,
}
BAD_FILES = {
    "missing_field": (
        [GOOD, {k: v for k, v in GOOD.items() if k != "spacing"}],
        "entry 1: missing field 'spacing'",
    ),
    "wrong_type": (
        [GOOD, GOOD | {"angle": "ten"}],
        "entry 1: design.angle = 'ten' is not a number",
    ),
    "out_of_range": ([GOOD | {"start": 2.0}], "entry 0: design.start = 2.0 m is outside"),
    "unknown_template": ([GOOD | {"template": "arch"}], "entry 0: design.template = 'arch'"),
    "not_a_list": ({"designs": []}, "expected a JSON list"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_load_designs_names_the_entry_and_problem(tmp_path, case):
    content, message = BAD_FILES[case]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(content))
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        D.load_designs(path)


# --- CLI ------------------------------------------------------------------------------------
def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "bricklax.sim.designs", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.slow
def test_cli_sample_then_plot_writes_a_png(tmp_path):
    out = tmp_path / "unseen.json"
    done = run_cli("sample", "--n", "12", "--split", "test", "--seed", "0", "--out", str(out))
    assert done.returncode == 0, done.stderr
    designs = D.load_designs(out)
    assert designs == list(D.unseen_split(12, seed=0).designs)
    png = tmp_path / "walls.png"
    done = run_cli("plot", str(out), "--out", str(png))
    assert done.returncode == 0, done.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


@pytest.mark.parametrize(
    "case",
    ["missing_field", "wrong_type", "out_of_range", "malformed", "missing_file", "bad_flag",
     "negative_n", "no_command"],
)
def test_cli_bad_input_exits_2_with_one_line(tmp_path, case):
    path = tmp_path / "bad.json"
    args = ["plot", str(path), "--out", str(tmp_path / "w.png")]
    if case in BAD_FILES:
        path.write_text(json.dumps(BAD_FILES[case][0]))
        expected = BAD_FILES[case][1]
    elif case == "malformed":
        path.write_text('[{"template": "linear", ')
        expected = "not valid JSON"
    elif case == "missing_file":
        expected = "No such file"
    elif case == "negative_n":
        args = ["sample", "--n", "-3", "--out", str(path)]
        expected = "n = -3 must be >= 0"
    elif case == "no_command":
        args = []
        expected = "required: command"
    else:
        args = ["sample", "--n", "5", "--split", "holdout", "--out", str(path)]
        expected = "invalid choice: 'holdout'"
    done = run_cli(*args)
    assert done.returncode == 2, (done.returncode, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], done.stderr
    assert "Traceback" not in done.stderr


def test_cli_schema_describes_what_load_designs_accepts(tmp_path):
    """`python -m bricklax.sim.designs schema` (eval.py --help points to it) prints a JSON Schema
    that accepts the designs load_designs accepts and rejects the ones it rejects."""
    import jsonschema  # a dev dependency (pyproject.toml)
    done = run_cli("schema")
    assert done.returncode == 0, done.stderr
    schema = json.loads(done.stdout)
    assert schema == json.loads(json.dumps(D.designs_schema()))
    good = [d.to_dict() for d in D.unseen_split(6, seed=0).designs]
    jsonschema.validate(good, schema)
    for content, _ in BAD_FILES.values():
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(content, schema)
    assert good[1]["template"] == "curvilinear"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate([{**good[1], "template": "linear"}], schema)  # linear with a wave


def test_every_upper_brick_has_its_centre_over_the_course_below():
    """Statics of the bond: a released brick whose centre is not over a brick below tips."""
    half = 0.5 * cell.BRICK_SIZE[0]
    for design in corner_designs():
        s = D.brick_arc_lengths(design.spacing).reshape(C, N)
        for c in range(1, C):
            over = np.abs(s[c][:, None] - s[c - 1][None, :]) < half - 0.02  # 2 cm margin
            assert over.any(axis=1).all(), (design, c)
