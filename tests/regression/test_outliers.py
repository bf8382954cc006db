"""Outlier safety of the whole mission: bad data injected into a simulated mission's event
stream (the same stream a CSV log gives) is caught where the issue says it must be.

- a spurious landmark measurement of a mapped known id is gated by the robot's filter;
- a corrupted robot-robot measurement is rejected by the leader's gate and the global map is
  the clean mission's;
- a wrong transform is refused and a later correct one rebuilds the global map;
- a wrong transform that could not be checked (two shared landmarks) is replaced by the later
  correct one, and the final global map is the clean mission's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from mrslam.events import Event, EventLog, Scan, Sighting
from mrslam.geometry import transform_error
from mrslam.io.scenario import load_scenario
from mrslam.sim.events import simulation_events
from mrslam.sim.scenario import Scenario, SimulationLog, simulate
from mrslam.team import MissionResult, run_mission

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]


def _scenario(gate: float | None = None, **team: object) -> Scenario:
    # FastSLAM 2.0: its chi-square gate is under test (the scenario file may pick the smoother)
    flt: dict[str, object] = {"estimator": "fastslam", "particles": 20}
    if gate is not None:
        flt["known_gate_probability"] = gate
    over: dict[str, object] = {"filter": flt}
    if team:
        over["team"] = dict(team)
    return load_scenario(REPO / "configs" / "two_robots.toml", over)


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return _scenario()


@pytest.fixture(scope="module")
def sim(scenario: Scenario) -> SimulationLog:
    return simulate(scenario)


@pytest.fixture(scope="module")
def stream(sim: SimulationLog) -> EventLog:
    return simulation_events(sim)


@pytest.fixture(scope="module")
def clean(scenario: Scenario, stream: EventLog) -> MissionResult:
    return run_mission(scenario, events=stream)


def _edited(stream: EventLog, edit: Callable[[Event], Event | None]) -> EventLog:
    """The stream with every event passed through ``edit`` (None drops it)."""
    events = tuple(e for e in (edit(ev) for ev in stream.events) if e is not None)
    return dataclasses.replace(stream, events=events)


def _step(stream: EventLog, e: Sighting) -> int:
    """The control step of a fixed-rate stream's sighting (events carry times)."""
    assert stream.dt_s is not None
    return round(e.t_s / stream.dt_s)


def _leader_sighting_off(stream: EventLog, step: int, range_m: float = 0.0,
                         bearing_rad: float = 0.0) -> EventLog:
    """The stream with the leader's (robot 1's) sighting at ``step`` off by the given amounts."""

    def corrupt(e: Event) -> Event:
        if isinstance(e, Sighting) and _step(stream, e) == step and e.observer_id == 1:
            return dataclasses.replace(e, range_m=e.range_m + range_m,
                                       bearing_rad=e.bearing_rad + bearing_rad)
        return e

    return _edited(stream, corrupt)


def _same_global_map(a: MissionResult, b: MissionResult) -> bool:
    assert a.global_map is not None and b.global_map is not None
    return (len(a.global_map) == len(b.global_map)
            and np.array_equal(a.global_map.map.means, b.global_map.map.means)
            and np.array_equal(a.global_map.map.covs, b.global_map.map.covs))


def test_clean_mission_merges_both_robots(clean: MissionResult) -> None:
    assert [rv.method for rv in clean.rendezvous] == ["inter_robot", "data_association"]
    assert all(rv.accepted for rv in clean.rendezvous)
    assert clean.global_map is not None and clean.global_map.robots == (1, 2)


def _spurious_target(stream: EventLog) -> tuple[int, int]:
    """Robot 1's last scan of a landmark it had seen in at least 20 earlier scans: (event index,
    landmark id)."""
    seen: dict[int, int] = {}
    best = None
    for i, e in enumerate(stream.events):
        if isinstance(e, Scan) and e.robot_id == 1:
            for lid in e.ids.tolist():
                if seen.get(lid, 0) >= 20:
                    best = (i, lid)
                seen[lid] = seen.get(lid, 0) + 1
    assert best is not None
    return best


def _landmark(res: MissionResult, lid: int) -> np.ndarray:
    m = res.robot_map(1)
    return m.means[int(np.flatnonzero(m.ids == lid)[0])]


def test_spurious_landmark_measurement_is_gated(scenario, stream, clean) -> None:
    index, lid = _spurious_target(stream)
    scan = stream.events[index]
    assert isinstance(scan, Scan)
    k = int(np.flatnonzero(scan.ids == lid)[0])
    z = scan.z.copy()
    z[k, 0] += 5.0  # 5 m too far: about 50 sigma of the range noise

    def inject(e: Event) -> Event:
        return dataclasses.replace(e, z=z) if e is scan else e

    bad = _edited(stream, inject)
    gated = run_mission(scenario, events=bad)
    assert gated.filters[1].n_gated == clean.filters[1].n_gated + 1
    moved = np.linalg.norm(_landmark(gated, lid) - _landmark(clean, lid))
    # without the gate the same measurement drags the landmark (the gate is what protects it)
    off = _scenario(gate=1.0)
    ref = run_mission(off, events=stream)
    dragged = run_mission(off, events=bad)
    assert dragged.filters[1].n_gated == ref.filters[1].n_gated == 0
    dragged_by = np.linalg.norm(_landmark(dragged, lid) - _landmark(ref, lid))
    assert moved < 0.2 < dragged_by, (moved, dragged_by)


def test_corrupted_robot_measurement_is_rejected(scenario, stream, clean) -> None:
    res = run_mission(scenario, events=_leader_sighting_off(stream, clean.rendezvous[1].step,
                                                            range_m=5.0))
    rv = res.rendezvous[1]
    assert "ranges disagree" in rv.robot_gate
    assert rv.alternatives["inter_robot"]["success"] is False  # not used at all
    assert rv.accepted and rv.method == "data_association"
    assert _same_global_map(res, clean)


def test_wrong_transform_refused_then_correct_one_rebuilds_the_map(sim, stream) -> None:
    """Inter-robot alignment only, with the first encounter dropped: the leader's bearing of the
    follower at the next one is 0.5 rad off (both ranges still agree, and there is no earlier
    transform to gate it against), so the transform is wrong; its 15 shared landmarks refuse it.
    A rendezvous 2 s later with good measurements is accepted and puts the follower's map in."""
    scn = _scenario(strategy="inter_robot", rendezvous_gap_s=1.0)
    sightings = sorted({_step(stream, e) for e in stream.events if isinstance(e, Sighting)})
    first = next(s for s in sightings if s > sightings[0] + 1000)  # the second encounter
    later = first + 72

    def edit(e: Event) -> Event | None:
        if not isinstance(e, Sighting):
            return e
        step = _step(stream, e)
        if step < first or first < step <= later:
            return None
        if step == first and e.observer_id == 1:
            return dataclasses.replace(e, bearing_rad=e.bearing_rad + 0.5)
        return e

    res = run_mission(scn, events=_edited(stream, edit))
    bad, good = res.rendezvous[0], res.rendezvous[1]
    assert bad.step == first and bad.success and not bad.accepted
    assert bad.check.startswith("refused: support")
    assert transform_error(bad.T, bad.T_true)[:2].max() > 10.0
    assert bad.global_map.robots == (1,)
    assert good.step > later and good.accepted, good.check
    assert transform_error(good.T, good.T_true)[:2].max() < 2.0
    assert good.global_map.robots == (1, 2)
    np.testing.assert_array_equal(res.transforms[2], good.T)
    gm = res.global_map_error()
    assert gm["duplicates"] == 0 and gm["landmark_rmse_aligned_m"] < 1.0


def test_unverifiable_wrong_transform_is_replaced_by_the_later_one(scenario, stream,
                                                                   clean) -> None:
    """The first rendezvous shares two landmarks, too few to check: a wrong inter-robot
    transform is accepted as unverified; the second rendezvous's transform replaces it and the
    final global map is exactly the clean mission's."""
    res = run_mission(scenario, events=_leader_sighting_off(stream, clean.rendezvous[0].step,
                                                            bearing_rad=0.5))
    first, second = res.rendezvous
    assert first.accepted and "unverified" in first.check
    assert transform_error(first.T, first.T_true)[:2].max() > 5.0
    assert second.accepted and "replaces the earlier transform" in second.check
    assert _same_global_map(res, clean)
