"""Metrics as the authors computed them: cropping, distance, collision events, disagreement."""

import numpy as np
import pandas as pd
import pytest

from aerohaptix.loop.metrics import (
    AUTHORITY,
    compute_metrics,
    count_collision_events,
    count_contact_episodes,
    crop_indices,
    trimmed_mean,
)


@pytest.mark.parametrize(
    "collided, objects, expected",
    [
        ([0, 0, 0, 0], [-1, -1, -1, -1], 0),
        ([1, 1, 1, 0], [3, 3, 3, -1], 1),  # one contact over several frames
        ([1, 0, 1, 0], [3, -1, 3, -1], 1),  # a gap of 1 frame (< 1 s): the same event
        ([1, 1, 0, 0], [3, 5, -1, -1], 2),  # the object changed
        ([1, 0, 1, 1], [3, -1, 5, 3], 3),  # changed, then changed back
    ],
)
def test_event_counting_on_constructed_sequences(collided, objects, expected):
    t = np.arange(len(collided)) * 0.02
    assert count_collision_events(t, collided, objects) == expected


def test_events_split_after_more_than_one_second():
    t = np.array([0.0, 0.02, 1.02, 1.04, 2.05])
    col = np.ones(5, dtype=bool)
    obj = np.full(5, 7)
    # 0.02 -> 1.02 is exactly 1 s: not more than 1 s, same event; 1.04 -> 2.05 is 1.01 s: new event
    assert count_collision_events(t, col, obj) == 2
    assert count_collision_events(t, col, obj, gap=2.0) == 1
    with pytest.raises(ValueError, match="equal lengths"):
        count_collision_events(t, col[:3], obj)


def test_crop_from_first_command_to_first_frame_past_goal():
    along = np.array([0, 0, 0, 10, 30, 49.9, 50.1, 60, 70.0])
    cmd = np.array([0, 0, 1, 1, 1, 1, 1, 1, 1.0])
    assert crop_indices(along, cmd, 50.0) == (2, 6, True)
    assert crop_indices(along[:6], cmd[:6], 50.0) == (2, 5, False)
    assert crop_indices(along, np.zeros(9), 50.0)[2] is False


def _log(q, cmd, col, obj, uref, usafe, dt=0.02):
    n = len(q)
    q = np.asarray(q, float)
    d = {"t": np.arange(n) * dt, "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "along": q[:, 0],
         "collided": np.asarray(col, bool), "collision_object": np.asarray(obj)}
    for k, ax in enumerate("xyz"):
        d[f"vcmd_{ax}"] = np.asarray(cmd, float)[:, k]
        d[f"u_ref_{ax}"] = np.asarray(uref, float)[:, k]
        d[f"u_safe_{ax}"] = np.asarray(usafe, float)[:, k]
    return pd.DataFrame(d)


def test_compute_metrics_on_a_constructed_log():
    q = [(0, 0, 0), (0, 0, 0), (3, 4, 0), (6, 8, 0), (60, 8, 0), (70, 8, 0)]
    cmd = [(0, 0, 0), (1, 0, 0), (1, 0, 0), (1, 0, 0), (1, 0, 0), (1, 0, 0)]
    col = [0, 0, 1, 1, 0, 0]
    obj = [-1, -1, 4, 4, -1, -1]
    uref = np.zeros((6, 3))
    usafe = np.zeros((6, 3))
    usafe[2] = (0, 3, 4)  # |diff| 5 in one of the 4 cropped frames
    m = compute_metrics(_log(q, cmd, col, obj, uref, usafe), goal=50.0)
    assert m["distance_m"] == pytest.approx(5 + 5 + 54)
    assert m["duration_s"] == pytest.approx(0.06)
    assert m["collision_events"] == 1
    assert m["collided_frames"] == 2
    assert m["input_disagreement"] == pytest.approx(5 / 4)
    assert m["mean_speed_mps"] == pytest.approx(64 / 0.06)
    assert m["completed"] is True
    assert m["frames"] == 4
    with pytest.raises(ValueError, match="lacks columns"):
        compute_metrics(pd.DataFrame({"t": [0.0]}))


def test_one_huge_frame_dominates_the_mean_but_not_the_robust_companions():
    """The issue's case: one frame of 42,331 m/s^2 among ordinary ones."""
    n = 200
    q = np.column_stack([np.linspace(0, 60, n), np.zeros(n), np.zeros(n)])
    cmd = np.tile([1.0, 0, 0], (n, 1))
    uref = np.zeros((n, 3))
    usafe = np.zeros((n, 3))
    rng = np.random.default_rng(3)
    usafe[:, 1] = rng.uniform(0.5, 1.5, n)  # ordinary disagreement about 1 m/s^2
    usafe[50, 1] = 42331.0
    log = _log(q, cmd, np.zeros(n), np.full(n, -1), uref, usafe)
    m = compute_metrics(log, goal=50.0)
    crop = usafe[: m["frames"], 1]
    assert m["input_disagreement"] == pytest.approx(crop.mean())
    assert m["input_disagreement"] > 200  # the authors' mean is dominated by one frame
    assert m["input_disagreement_median"] == pytest.approx(np.median(crop))
    assert 0.5 < m["input_disagreement_median"] < 1.5
    assert 0.5 < m["input_disagreement_trim10"] < 1.5
    assert m["barrier_frames"] == -1  # no barriers given
    from scipy.stats import trim_mean

    assert m["input_disagreement_trim10"] == pytest.approx(trim_mean(crop, 0.1))
    assert trimmed_mean(np.array([])) == 0.0
    assert trimmed_mean(np.array([1.0, 2.0, 100.0]), 0.34) == 2.0
    # the frame beyond the vehicle's authority is flagged, and the bounded mean caps it there
    assert m["authority_frames"] == 1
    capped = np.minimum(crop, AUTHORITY)
    assert m["input_disagreement_bounded"] == pytest.approx(capped.mean())
    assert m["input_disagreement_bounded"] < 1.6
    assert compute_metrics(log, goal=50.0, authority=50000.0)["authority_frames"] == 0


def test_the_vehicle_authority_is_its_speed_limit_over_its_time_constant():
    from aerohaptix.sim import VehicleParams

    v = VehicleParams()
    assert AUTHORITY == pytest.approx(v.max_speed / v.tau)


@pytest.mark.parametrize(
    "t, collided, expected",
    [
        ([0.0, 0.02, 0.04], [0, 0, 0], 0),
        ([0.0, 0.02, 0.04, 0.06], [1, 1, 1, 1], 1),
        ([0.0, 0.5, 1.0, 1.5], [1, 0, 1, 1], 1),  # gaps of 1 s or less merge
        ([0.0, 1.01, 1.03], [1, 1, 1], 2),  # more than 1 s apart: two episodes
    ],
)
def test_contact_episodes_on_constructed_sequences(t, collided, expected):
    assert count_contact_episodes(t, collided) == expected


def test_a_wedged_contact_alternating_objects_is_one_episode_many_events():
    """The issue's case: wedged between two bars, the collided object alternates frame to frame."""
    n = 100
    t = np.arange(n) * 0.02
    col = np.zeros(n, bool)
    col[20:60] = True
    obj = np.full(n, -1)
    obj[20:60] = np.where(np.arange(40) % 2, 7, 8)
    assert count_collision_events(t, col, obj) == 40  # the authors' rule counts every switch
    assert count_contact_episodes(t, col) == 1
    q = np.column_stack([np.linspace(0, 60, n), np.zeros(n), np.zeros(n)])
    m = compute_metrics(_log(q, np.tile([1.0, 0, 0], (n, 1)), col, obj, np.zeros((n, 3)), np.zeros((n, 3))))
    assert (m["collision_events"], m["contact_episodes"]) == (40, 1)
    assert m["collided_s"] == pytest.approx(40 * 0.02)
    with pytest.raises(ValueError, match="equal lengths"):
        count_contact_episodes(t, col[:3])


def test_barrier_frames_count_frames_inside_inflated_obstacles_not_walls():
    from aerohaptix.sim import Obstacle, Scene, Tunnel

    scene = Scene(Tunnel("forward", length=20.0), (Obstacle(0, "sphere", (10.0, 0.0, 0.0), (0.5, 0.5, 0.5)),))
    bar = scene.to_cbf("paper")  # sphere barrier radius 0.5 + 0.717 m
    xs = np.array([0.0, 8.0, 8.9, 9.5, 10.0, 11.0, 11.3, 12.0, 25.0])
    q = np.column_stack([xs, np.zeros(9), np.full(9, 2.2)])  # 2.2 m up: inside the ceiling plane's 1 m offset
    q[3:7, 2] = 0.0
    n = len(xs)
    log = _log(q, np.tile([1.0, 0, 0], (n, 1)), np.zeros(n), np.full(n, -1), np.zeros((n, 3)), np.zeros((n, 3)))
    m = compute_metrics(log, goal=20.0, barrier=bar)
    inside = np.hypot(xs - 10.0, q[:, 2]) < 0.5 + 0.717
    assert m["barrier_frames"] == int(inside.sum()) == 3
