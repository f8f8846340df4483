"""Latency figures come from the emulator and agree with the paper's measurements."""

from __future__ import annotations

import pytest

from aerohaptix.protocol import BYTE_TIME_S
from aerohaptix.vest.latency import (
    END_TO_END_LIMIT_S,
    PAPER_CHAIN_S,
    chain_unit_latency,
    compare_orders,
    full_update_latency,
    latency_budget,
    unit_latencies,
)
from aerohaptix.vest.layout import builtin_layout

LAYOUT = builtin_layout()


def test_twentieth_unit_within_ten_percent_of_the_paper():
    assert chain_unit_latency(19) == pytest.approx(PAPER_CHAIN_S, rel=0.10)
    assert chain_unit_latency(19, start=False) == pytest.approx(PAPER_CHAIN_S, rel=0.01)
    # a start carries one more byte than a stop
    assert chain_unit_latency(7) - chain_unit_latency(7, start=False) == pytest.approx(BYTE_TIME_S)


def test_latency_follows_the_emulator_not_constants():
    slow = chain_unit_latency(19, hop_processing_s=100e-6)
    assert slow - chain_unit_latency(19) == pytest.approx(20 * (100e-6 - 29.5e-6))


def test_unit_latencies_grow_with_address():
    lat = unit_latencies(LAYOUT)
    assert len(lat) == len(LAYOUT)
    for chain in LAYOUT.chains():
        rows = sorted((u for u in lat if u.chain == chain), key=lambda u: u.address)
        starts = [u.start_s for u in rows]
        assert starts == sorted(starts) and len(set(starts)) == len(starts)
        assert all(u.stop_s < u.start_s for u in rows)


def test_full_update_orders():
    cmp = compare_orders(LAYOUT)
    assert cmp.naive.writes == cmp.optimised.writes == 4
    assert cmp.optimised.worst_s <= cmp.naive.worst_s and cmp.improvement_s >= 0
    assert cmp.optimised.worst_wire_s <= cmp.naive.worst_wire_s
    ideal = compare_orders(builtin_layout("ideal-32"))
    assert ideal.optimised.worst_s < ideal.naive.worst_s
    assert set(cmp.naive.per_chain_s) == set(LAYOUT.chains())
    assert cmp.naive.worst_s == max(cmp.naive.per_chain_s.values())
    # four serialised BLE writes dominate a 32-actuator update
    assert cmp.optimised.worst_s > 4 * 0.014
    one_write = full_update_latency(LAYOUT, per_write=20, ble_write_interval_s=0.0)
    assert one_write.worst_s < cmp.optimised.worst_s
    with pytest.raises(ValueError, match="order"):
        full_update_latency(LAYOUT, order="random")


def test_budget_against_the_paper():
    b = latency_budget()
    assert b.total_s == pytest.approx(b.paper_total_s, rel=0.02)  # 23 ms
    assert b.within_limit and b.chain_within_limit and b.limit_s == END_TO_END_LIMIT_S
    assert [r.paper_s for r in b.rows] == [0.005, 0.001, 0.014, 0.0025]
    with_layout = latency_budget(LAYOUT, protocol="slots")
    assert with_layout.full_update is not None
    assert with_layout.full_update_total_s == pytest.approx(
        0.006 + with_layout.full_update.worst_s
    )
    fast_radio = latency_budget(LAYOUT, ble_latency_s=0.005, protocol="slots")
    assert fast_radio.full_update_total_s < with_layout.full_update_total_s
    assert latency_budget(units=5).chain_s == pytest.approx(chain_unit_latency(4))
    one_write = latency_budget(LAYOUT, per_write=20, protocol="slots").full_update
    assert one_write is not None and one_write.writes == 2  # per_write is not ignored
    assert with_layout.full_update.writes == 4


def test_the_json_firmware_takes_a_write_per_command_and_is_the_authors_vests_default():
    """The study's firmware: one JSON object a write, writes serialised, a stop written twice."""
    json_full = full_update_latency(LAYOUT, protocol="json")
    slots_full = full_update_latency(LAYOUT, protocol="slots")
    assert json_full.protocol == "json" and json_full.writes == len(LAYOUT) == 32
    # the last of 32 serialised writes (14 ms apart) leaves at 31 x 14 ms and arrives 14 ms later
    assert 32 * 0.014 < json_full.worst_s < 32 * 0.014 + json_full.worst_wire_s
    assert json_full.worst_s > 7 * slots_full.worst_s
    assert json_full.worst_wire_s < slots_full.worst_wire_s  # one command on a chain at a time
    stops = full_update_latency(LAYOUT, protocol="json", levels=[0] * len(LAYOUT))
    assert stops.writes == 64  # each stop twice; a unit stops on the first
    # the last unit's first stop is write 63 of 64: it acts then, not on its second copy
    assert 63 * 0.014 < stops.worst_s < 64 * 0.014
    # the budget follows the firmware profile: aerohaptix-32 is the study's v1-json
    default = latency_budget(LAYOUT)
    assert default.full_update is not None and default.full_update.protocol == "json"
    assert default.full_update.worst_s == json_full.worst_s and not default.within_limit
    assert latency_budget(builtin_layout("ideal-32")).full_update.protocol == "slots"
    with pytest.raises(ValueError, match="protocol"):
        full_update_latency(LAYOUT, protocol="morse")


def test_the_control_unit_writes_the_chains_one_after_another():
    """Issue 19: every published control unit bit-bangs its chains in turn (EspSoftwareSerial)."""
    from aerohaptix.vest.latency import chains_in_parallel

    ideal = builtin_layout("ideal-32")
    seq = full_update_latency(ideal)
    par = chains_in_parallel(ideal)
    # farthest-first on ideal-32: 2.7 ms on the chains one after another, not the 1.35 ms in parallel
    assert seq.worst_wire_s == pytest.approx(2.689e-3, abs=2e-6)
    assert par.worst_wire_s == pytest.approx(1.352e-3, abs=2e-6)
    # a write's 8 commands for 4 chains: the 8th goes out after 7 others' bytes
    assert seq.worst_wire_s > par.worst_wire_s + 6 * 2 * BYTE_TIME_S
    # JSON batching: 7 objects a write instead of one, executed in turn
    batched = full_update_latency(LAYOUT, protocol="json", json_per_write=7, order="naive")
    single = full_update_latency(LAYOUT, protocol="json", order="naive")
    assert batched.writes == 5 and single.writes == 32
    assert batched.worst_s < single.worst_s / 5
    budget = latency_budget(LAYOUT, json_per_write=7)
    assert budget.full_update.writes == 5 and "A4" in budget.rows[-1].source
