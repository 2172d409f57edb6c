"""The fallback route library (ptpnet_core.routes): its file, the nearest routes, and the
fallback where the refined prediction is rejected."""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest
from test_refine import R_E, WALL_Z, K, trajectory, wall

from ptpnet_core import se3
from ptpnet_core.errors import GeometryError
from ptpnet_core.hook import load_hook
from ptpnet_core.refine import RefineConfig, refine_trajectory, rejection
from ptpnet_core.routes import (
    ROUTES_FILE,
    RouteLibrary,
    RouteLibraryError,
    library_beside,
    refine_with_fallback,
)


@pytest.fixture(scope="module")
def hook():
    return load_hook()


def library_of(*trajectories: np.ndarray) -> RouteLibrary:
    names = [f"shoe_{i:03d}" for i in range(len(trajectories))]
    return RouteLibrary.from_trajectories(names, ["sneaker"] * len(names),
                                          np.stack(trajectories))


def test_routes_are_kept_in_their_goals_frame_and_anchored_at_another_goal():
    T = trajectory(WALL_Z - 0.05)
    library = library_of(T)
    np.testing.assert_allclose(library.routes_goal[0, -2], np.eye(4), atol=1e-12)
    # Anchored at its own goal, a route is itself; at a goal turned and moved, it turns and
    # moves with it, rigidly.
    np.testing.assert_allclose(library.anchored(T, 0), T, atol=1e-12)
    other = T.copy()
    other[-2] = se3.make_transform(se3.rot_z(0.4) @ R_E, [0.02, 0.01, 0.6])
    placed = library.anchored(other, 0)
    np.testing.assert_allclose(placed[-2], other[-2], atol=1e-12)
    np.testing.assert_allclose(se3.invert(placed[-2]) @ placed, library.routes_goal[0],
                               atol=1e-12)
    # The trajectory's own approach plays no part in the anchoring.
    other[:3, :3, 3] += 1.0
    np.testing.assert_allclose(library.anchored(other, 0), placed, atol=1e-12)


def test_the_nearest_routes_are_those_whose_approach_is_nearest_in_the_goals_frame():
    base = trajectory(WALL_Z - 0.05)
    far, near, middle = base.copy(), base.copy(), base.copy()
    for T, offset in ((far, 0.04), (near, 0.005), (middle, 0.02)):
        T[1:-2, 2, 3] -= offset       # the approach only
    T[0, 2, 3] += 0.3                  # the start does not count
    library = library_of(far, near, middle)
    # The prediction: the base route somewhere else entirely, with its goal turned.
    move = se3.make_transform(se3.rot_y(0.7), [0.1, -0.05, 0.2])
    prediction = move @ base
    ranked = library.nearest(prediction, 3)
    assert [j for j, _ in ranked] == [1, 2, 0]
    np.testing.assert_allclose([d for _, d in ranked], [0.005, 0.02, 0.04], atol=1e-9)
    assert [j for j, _ in library.nearest(prediction, 1)] == [1]
    assert library.nearest(prediction, 0) == []
    with pytest.raises(GeometryError, match="has 8 waypoints, the routes 9"):
        library.nearest(prediction[1:], 2)


def test_a_rejected_prediction_is_replaced_by_the_first_route_that_clears_the_wall(hook):
    depth, mask = wall()
    # The prediction's approach runs on the wall; it may move 1 mm: rejected.
    stuck = RefineConfig(max_shift_m=0.001, max_goal_shift_m=0.0005, fallback_routes=2)
    prediction = trajectory(WALL_Z)
    alone = refine_trajectory(prediction, depth, mask, K, hook, stuck)
    assert rejection(alone, stuck)
    # Two training routes to the same goal: one on the wall as well (nearer), one 5 cm off it.
    inside, clear = trajectory(WALL_Z + 0.001), trajectory(WALL_Z - 0.05)
    library = library_of(clear, inside)
    result = refine_with_fallback(prediction, depth, mask, K, hook, stuck, library)
    assert not rejection(result, stuck)
    assert result.route == "shoe_000" and result.routes_tried == 2
    np.testing.assert_allclose(result.trajectory, clear, atol=1e-12)
    assert "training route of shoe_000" in result.reason and "route 2 of 2" in result.reason
    # Asked for one route only, the nearest (on the wall) is refused too: the prediction's
    # refinement comes back, rejected, and says so.
    one = replace(stuck, fallback_routes=1)
    refused = refine_with_fallback(prediction, depth, mask, K, hook, one, library)
    assert rejection(refused, one) and refused.route == "" and refused.routes_tried == 1
    np.testing.assert_allclose(refused.trajectory, alone.trajectory)
    assert "none of the 1 nearest training routes" in refused.reason
    # No fallback asked for, or no library: the refinement alone.
    for config, lib in ((replace(stuck, fallback_routes=0), library), (stuck, None)):
        same = refine_with_fallback(prediction, depth, mask, K, hook, config, lib)
        assert same.route == "" and same.routes_tried == 0 and rejection(same, config)
        np.testing.assert_allclose(same.trajectory, alone.trajectory)


def test_a_prediction_that_passes_is_never_replaced(hook):
    depth, mask = wall()
    config = RefineConfig()
    prediction = trajectory(WALL_Z - 0.003)   # refined clear of the wall
    library = library_of(trajectory(WALL_Z - 0.05))
    result = refine_with_fallback(prediction, depth, mask, K, hook, config, library)
    expected = refine_trajectory(prediction, depth, mask, K, hook, config)
    assert result.route == "" and result.routes_tried == 0 and not rejection(result, config)
    np.testing.assert_allclose(result.trajectory, expected.trajectory)


def test_the_library_file_round_trips_without_pickle_and_bad_files_are_named(tmp_path):
    library = library_of(trajectory(0.4), trajectory(0.45))
    path = library.save(tmp_path / ROUTES_FILE)
    loaded = RouteLibrary.load(path)
    assert loaded.names == library.names and loaded.families == library.families
    np.testing.assert_array_equal(loaded.routes_goal, library.routes_goal)
    # Beside a checkpoint it is found; beside another one there is none.
    (tmp_path / "model.pt").write_bytes(b"")
    assert library_beside(tmp_path / "model.pt").names == library.names
    other = tmp_path / "other"
    other.mkdir()
    assert library_beside(other / "model.pt") is None
    assert library_beside(tmp_path / "model.pt", waypoints=9).waypoints == 9
    with pytest.raises(RouteLibraryError, match="routes of 9 waypoints but the model beside "
                                                "it predicts 6"):
        library_beside(tmp_path / "model.pt", waypoints=6)
    # Bad files: each named.
    with pytest.raises(RouteLibraryError, match="no route library at"):
        RouteLibrary.load(tmp_path / "absent.npz")
    pickled = tmp_path / "pickled.npz"
    pickled.write_bytes(pickle.dumps({"routes_goal": library.routes_goal}))
    with pytest.raises(RouteLibraryError, match=r"not a readable \.npz route library"):
        RouteLibrary.load(pickled)
    wrong = tmp_path / "wrong.npz"
    np.savez(wrong, format=np.array("something-else"), version=np.array(1),
             names=np.array(["a"]), families=np.array(["b"]), routes_goal=np.zeros((1, 9, 4, 4)))
    with pytest.raises(RouteLibraryError, match="format is 'something-else'"):
        RouteLibrary.load(wrong)
    newer = tmp_path / "newer.npz"
    np.savez(newer, format=np.array("ptpnet-routes"), version=np.array(2),
             names=np.array(["a"]), families=np.array(["b"]),
             routes_goal=library.routes_goal[:1])
    with pytest.raises(RouteLibraryError, match="version 2"):
        RouteLibrary.load(newer)
    # Cut short or damaged (as a copy interrupted part way leaves it): named, never a
    # zipfile or zlib traceback.
    whole = path.read_bytes()
    damaged = bytearray(whole)
    directory = whole.rindex(b"PK\x01\x02")
    damaged[directory:directory + 8] = b"\xff" * 8
    for n, data in enumerate((b"", whole[:10], whole[:len(whole) // 2], bytes(damaged))):
        cut = tmp_path / f"cut{n}.npz"
        cut.write_bytes(data)
        with pytest.raises(RouteLibraryError, match=rf"cut{n}\.npz is not a readable \.npz "
                                                    "route library"):
            RouteLibrary.load(cut)
    nan = library.routes_goal.copy()
    nan[0, 1, 0, 3] = np.nan
    bad = tmp_path / "nan.npz"
    np.savez(bad, format=np.array("ptpnet-routes"), version=np.array(1),
             names=np.array(library.names), families=np.array(library.families),
             routes_goal=nan)
    with pytest.raises(RouteLibraryError, match=r"nan\.npz: routes hold NaN or inf"):
        RouteLibrary.load(bad)
    with pytest.raises(RouteLibraryError, match="goal waypoint"):
        RouteLibrary(("a",), ("b",), trajectory(0.4)[None])
    with pytest.raises(RouteLibraryError, match="2 routes but 1 names"):
        RouteLibrary(("a",), ("b", "c"), library.routes_goal)


class _Manifest:
    """The part of ``dataset.DatasetManifest`` the library reads."""

    root = "somewhere"

    def __init__(self, shoes: dict, splits: dict) -> None:
        self.shoes, self.splits = shoes, splits

    def shoes_in(self, split: str) -> list[str]:
        return [n for n in self.splits.get(split, []) if n in self.shoes]


def test_only_the_training_shoes_go_into_the_library():
    def record(family: str, split: str, z: float) -> dict:
        return {"family": family, "split": split,
                "trajectory_S": se3.matrices_to_waypoints(trajectory(z)).tolist()}

    shoes = {"boot_000": record("boot", "train", 0.40), "pump_000": record("pump", "train", 0.42),
             "boot_100": record("boot", "held_out_instances", 0.44),
             "oxford_000": record("oxford", "held_out_family", 0.46)}
    splits = {"train": ["boot_000", "pump_000", "boot_005"],   # boot_005 failed: not there
              "held_out_instances": ["boot_100"], "held_out_family": ["oxford_000"]}
    library = RouteLibrary.from_manifest(_Manifest(shoes, splits))
    assert library.names == ("boot_000", "pump_000") and library.families == ("boot", "pump")
    np.testing.assert_allclose(library.anchored(trajectory(0.42), 1), trajectory(0.42),
                               atol=1e-12)
    with pytest.raises(RouteLibraryError, match="no planned shoe in"):
        RouteLibrary.from_manifest(_Manifest(shoes, {"train": []}))


def test_the_shipped_library_holds_the_training_routes_of_the_shipped_model():
    from ptpnet_core.paths import models_dir

    library = library_beside(models_dir() / "ptpnet_compact" / "model.pt")
    assert library is not None and library.waypoints == 9
    families = set(library.families)
    assert families == {"boot", "high_heel", "loafer", "pump", "sneaker"}
    # Held out: the oxfords (a family) and the instances numbered 100 and up.
    assert not any(int(n.rsplit("_", 1)[1]) >= 100 for n in library.names)
