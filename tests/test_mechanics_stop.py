"""The coupling loop stops the mechanics at the first solve past the model's validity.

A grain that left its lattice neighbours no longer flanks the throats the flow
reads radii off, and the linear spring chains would carry it on without bound
(S8 on spring at n = 50: 149 mm, 74 grain diameters, before this stop; with
moving pore volumes the collapsed cells then broke the pressure factorization).
From that solve on the grains stay put and the flow runs alone to breakthrough.
"""

from __future__ import annotations

import numpy as np
import pytest

import hmpnm
from hmpnm.case import paper


def _after(hist, event):
    return hist[hist["event"] > event]


@pytest.mark.slow
def test_s8_with_moving_volumes_reaches_breakthrough_with_the_grains_held_after_event_1():
    r = hmpnm.run(paper("S8"), pore_volumes="moving")
    s = r.summary
    assert s["breakthrough"] and s["pore_volumes"] == "moving"
    assert s["valid"] is False
    # The very first solve moves a grain 11.5 diameters and 0.28 of the domain.
    assert s["mechanics_stopped_at_event"] == 1
    assert "grain diameters" in s["mechanics_stopped_reason"]
    assert "of the domain" in s["mechanics_stopped_reason"]
    later = _after(r.history, 1)
    assert len(later) and not later["coupled"].any()
    assert set(later["max_displacement_m"]) == {s["max_displacement_m"]}


@pytest.mark.slow
def test_the_mechanics_stops_at_the_first_coupled_event_past_one_grain_diameter_once_open():
    """S16, n = 50, spring: the stop event is the first coupled event whose largest
    displacement so far exceeds one grain diameter (2 mm) with a contact open so
    far, read off the history rows, not off the loop's own bookkeeping."""
    r = hmpnm.run(paper("S16"))
    s = r.summary
    d = 2.0 * r.case.grains.radius_m
    coupled = r.history[r.history["coupled"]]
    u = np.maximum.accumulate(coupled["max_displacement_m"].to_numpy())
    opened = np.maximum.accumulate(coupled["open_contacts"].to_numpy()) > 0
    past = np.flatnonzero(opened & (u > d))
    assert past.size, "S16 at n = 50 is expected to leave validity on spring"
    first = int(coupled["event"].iloc[past[0]])
    assert s["mechanics_stopped_at_event"] == first
    assert "grain diameters" in s["mechanics_stopped_reason"]
    assert 1 < first < s["events"]
    assert not _after(r.history, first)["coupled"].any()
    u_final = np.hypot(*r.fields["grain_displacement_m"].T).max()
    assert u_final == pytest.approx(s["max_displacement_m"], rel=1e-12)
