"""Multi-robot scenarios run through pybuzz.CommHub, with asserted outcomes."""
from __future__ import annotations

import os

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path
from scipy.spatial.distance import cdist

import pybuzz
from pybuzz.hub import ChannelModel

from hub_helpers import SCRIPTS, line_positions

MUTUAL3 = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.8, 0.0]])


def range_graph(pos: np.ndarray, r: float) -> csr_matrix:
    """Adjacency of the robots within r (computed independently of the hub)."""
    d = cdist(pos, pos)
    adj = (d <= r) & ~np.eye(len(pos), dtype=bool)
    return csr_matrix(adj.astype(np.int8))


# ------------------------------------------------------------- gradient
def test_gradient_equals_bfs_distance(make_hub):
    rng = np.random.default_rng(3)
    n = 40
    pos = rng.uniform(0, 7, (n, 3))
    pos[:, 2] = 0
    hub = make_hub(comm_range=1.5)
    vms = hub.spawn(range(n), os.path.join(SCRIPTS, "gradient.bzz"))
    bfs = shortest_path(range_graph(pos, 1.5), unweighted=True, indices=0)
    reach = np.isfinite(bfs)
    expected = np.where(reach, bfs, 65535).astype(int).tolist()
    diameter = int(bfs[reach].max())
    assert diameter >= 4 and reach.sum() > n // 2
    for _ in range(diameter):
        hub.step(pos)
    # hop h is known at step h + 1: the farthest robots are not there yet
    after_d = [vm.globals["hops"] for vm in vms]
    assert after_d == [e if e < diameter else 65535 for e in expected]
    hub.step(pos)
    assert [vm.globals["hops"] for vm in vms] == expected
    assert hub.errors == []


def test_gradient_follows_a_relay_removed_and_put_back(make_hub):
    pos = line_positions(5)
    hub = make_hub(comm_range=1.5)
    vms = hub.spawn(range(5), os.path.join(SCRIPTS, "gradient.bzz"))
    for _ in range(6):
        hub.step(pos)
    assert [vm.globals["hops"] for vm in vms] == [0, 1, 2, 3, 4]
    relay = hub.remove(2)
    for _ in range(3):
        hub.step(np.delete(pos, 2, axis=0))
    # cut off: robots 3 and 4 only hear each other and count up (no path)
    assert [hub[i].globals["hops"] for i in (0, 1, 3, 4)] == [0, 1, 5, 6]
    hub.add(relay, init=False)
    for _ in range(4):      # the relay first hears its neighbours, then 1 hop per step
        hub.step(pos[[0, 1, 3, 4, 2]])
    assert [vm.globals["hops"] for vm in vms] == [0, 1, 2, 3, 4]


# ------------------------------------------------------------ stigmergy
STIG_FLOOD = """
board = stigmergy.create(1)
seen = nil
function init() { if (id == 0) board.put("k", 42) }
function step() { seen = board.get("k") }
"""


def test_stigmergy_write_reaches_h_hops_after_h_steps(make_hub):
    n = 6
    hub = make_hub(comm_range=1.5)
    vms = hub.spawn(range(n), STIG_FLOOD)
    pos = line_positions(n)
    for s in range(1, n + 1):
        hub.step(pos)
        assert [vm.globals.get("seen") for vm in vms] == [42 if i <= s - 1 else None
                                                     for i in range(n)], s
    assert hub.errors == []


STIG_CONCURRENT = """
v = stigmergy.create(2)
slot = nil
function init() { v.put("slot", id * 100) }
function step() { slot = v.get("slot") }
"""


def test_stigmergy_concurrent_writes_higher_id_wins(make_hub):
    hub = make_hub(comm_range=1.5)
    vms = hub.spawn([1, 2, 3], STIG_CONCURRENT)
    hub.step(MUTUAL3)
    assert [vm.globals["slot"] for vm in vms] == [100, 200, 300]
    for _ in range(3):
        hub.step(MUTUAL3)
        assert [vm.globals["slot"] for vm in vms] == [300, 300, 300]


def test_stigmergy_concurrent_writes_on_a_line_converge(make_hub):
    hub = make_hub(comm_range=1.5)
    vms = hub.spawn(range(5), STIG_CONCURRENT)
    pos = line_positions(5)
    for _ in range(8):
        hub.step(pos)
    assert [vm.globals["slot"] for vm in vms] == [400] * 5


STIG_HANDLER = """
v = stigmergy.create(2)
slot = nil
function init() {
  v.onconflict(function(key, local, remote) {
    if (local.robot < remote.robot) return local
    return remote
  })
  v.put("slot", id * 100)
}
function step() { slot = v.get("slot") }
"""


def test_stigmergy_conflict_handler_decides(make_hub):
    hub = make_hub(comm_range=1.5)
    vms = hub.spawn([1, 2, 3], STIG_HANDLER)
    for _ in range(4):
        hub.step(MUTUAL3)
    assert [vm.globals["slot"] for vm in vms] == [100, 100, 100]


# --------------------------------------------------------------- swarms
SWARM_KIN = """
s = swarm.create(1)
ran = 0
kin = -1
nonkin = -1
function init() { s.select(id % 2 == 0) }
function step() {
  ran = 0
  s.exec(function() {
    ran = 1
    kin = neighbors.kin().count()
    nonkin = neighbors.nonkin().count()
  })
}
"""


def test_swarm_select_exec_and_kin_counts(make_hub):
    rng = np.random.default_rng(7)
    n = 14
    pos = rng.uniform(0, 3, (n, 3))
    pos[:, 2] = 0
    adj = range_graph(pos, 1.5).toarray().astype(bool)
    even = np.arange(n) % 2 == 0
    hub = make_hub(comm_range=1.5)
    vms = hub.spawn(range(n), SWARM_KIN)
    hub.step(pos)
    # step 1: no membership known yet -> every neighbour is non-kin
    for i, vm in enumerate(vms):
        g = vm.globals
        if even[i]:
            assert (g["ran"], g["kin"], g["nonkin"]) == (1, 0, int(adj[i].sum()))
        else:
            assert (g["ran"], g["kin"], g["nonkin"]) == (0, -1, -1)
    for step in range(2, 25):
        hub.step(pos)
        for i, vm in enumerate(vms):
            g = vm.globals
            if even[i]:
                want = (1, int((adj[i] & even).sum()), int((adj[i] & ~even).sum()))
            else:
                want = (0, -1, -1)
            assert (g["ran"], g["kin"], g["nonkin"]) == want, (step, i)
    assert hub.errors == []


# ----------------------------------------------------------- broadcasts
HEARD = """
heard = {}
t = 0
function init() { neighbors.listen("hi", function(topic, value, sender) { heard[sender] = value }) }
function step() { t = t + 1  neighbors.broadcast("hi", id * 10) }
"""


def test_broadcasts_reach_exactly_the_robots_in_range(make_hub):
    rng = np.random.default_rng(11)
    a = rng.uniform(0, 2, (8, 3))
    b = rng.uniform(0, 2, (8, 3)) + [10.0, 0, 0]
    pos = np.vstack([a, b])
    pos[:, 2] = 0
    adj = range_graph(pos, 1.2).toarray().astype(bool)
    hub = make_hub(comm_range=1.2)
    vms = hub.spawn(range(16), HEARD)
    for _ in range(3):
        hub.step(pos)
    for i, vm in enumerate(vms):
        heard = dict(vm.globals["heard"])
        assert heard == {int(j): int(j) * 10 for j in np.flatnonzero(adj[i])}
    assert hub.totals.dropped == 0
    assert hub.totals.delivered == 2 * int(adj.sum())   # steps 2 and 3


RANGE_AT_SEND = """
t = 0
function init() {
  neighbors.listen("hi", function(topic, value, sender) { log("t=", t + 1, " heard ", value) })
}
function step() { t = t + 1  if (id == 1) neighbors.broadcast("hi", t) }
"""


def test_delivery_uses_range_at_send_time(make_hub, lines):
    hub = make_hub(comm_range=1.5)
    hub.spawn([1, 2], RANGE_AT_SEND)
    near = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    far = np.array([[0.0, 0, 0], [9.0, 0, 0]])
    for p in (near, far, near, near):      # steps 1..4
        hub.step(p)
    # sent at 1 (in range) -> heard at 2 although out of range then;
    # sent at 2 (out of range) -> never; sent at 3 (in range) -> heard at 4
    assert lines.lines == ["[R2] t=2 heard 1", "[R2] t=4 heard 3"]


def test_message_sent_in_step_t_is_processed_in_step_t_plus_1(make_hub, lines):
    hub = make_hub(comm_range=1.5)
    hub.spawn([1, 2], RANGE_AT_SEND)
    near = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    for _ in range(3):
        hub.step(near)
    assert lines.lines == ["[R2] t=2 heard 1", "[R2] t=3 heard 2"]


# --------------------------------------------------------------- channel
COUNTER = """
got = 0
function init() { neighbors.listen("c", function(topic, value, sender) { got = got + 1 }) }
function step() { neighbors.broadcast("c", 1) }
"""


def _run_counter(make_hub, channel: ChannelModel, steps: int = 6) -> tuple[list[int], object]:
    hub = make_hub(comm_range=10.0, channel=channel)
    vms = hub.spawn(range(5), COUNTER)
    pos = line_positions(5)
    for _ in range(steps):
        hub.step(pos)
    return [vm.globals["got"] for vm in vms], hub.totals


def test_loss_one_delivers_nothing(make_hub):
    got, totals = _run_counter(make_hub, ChannelModel(loss=1.0, seed=1))
    assert got == [0] * 5
    assert totals.delivered == 0
    assert totals.sent == 5 * 6
    assert totals.dropped == 5 * 4 * 5      # steps 2..6: 5 senders x 4 receivers


def test_loss_zero_delivers_everything(make_hub):
    got, totals = _run_counter(make_hub, ChannelModel(loss=0.0))
    assert got == [4 * 5] * 5
    assert totals.delivered == 5 * 4 * 5
    assert totals.dropped == 0
    assert totals.bytes_delivered == totals.delivered * 10   # 00 03 00 01 'c' 01 00 00 00 01


def test_partial_loss_is_seeded_and_reproducible(make_hub):
    a, ta = _run_counter(make_hub, ChannelModel(loss=0.5, seed=42), steps=20)
    b, tb = _run_counter(make_hub, ChannelModel(loss=0.5, seed=42), steps=20)
    c, tc = _run_counter(make_hub, ChannelModel(loss=0.5, seed=43), steps=20)
    assert a == b and ta.delivered == tb.delivered
    assert a != c
    total = 5 * 4 * 19
    assert ta.delivered + ta.dropped == total
    assert 0.35 * total < ta.delivered < 0.65 * total
    assert sum(a) == ta.delivered


def test_latency_delays_processing(make_hub, lines):
    hub = make_hub(comm_range=1.5, channel=ChannelModel(latency=2))
    hub.spawn([1, 2], RANGE_AT_SEND)
    near = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    for _ in range(5):
        hub.step(near)
    assert lines.lines == ["[R2] t=4 heard 1", "[R2] t=5 heard 2"]


BURST = """
t = 0
function init() {
  neighbors.listen("b", function(topic, value, sender) { log("t=", t + 1, " got ", value) })
}
function step() {
  t = t + 1
  if (id == 1 and t == 1) {
    neighbors.broadcast("b", 1)
    neighbors.broadcast("b", 2)
    neighbors.broadcast("b", 3)
  }
}
"""


def test_budget_limits_a_packet_and_keeps_the_rest_queued(make_hub, lines):
    # each message is 10 bytes: 2 (id) + 2 x (2 + 10) = 26 fits two of them
    hub = make_hub(comm_range=1.5, channel=ChannelModel(budget=26))
    hub.spawn([1, 2], BURST)
    near = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    sent = []
    for _ in range(3):
        sent.append(hub.step(near).sent)
    assert sent == [2, 1, 0]
    # newest first within one sender and step (the incoming-queue order)
    assert lines.lines == ["[R2] t=2 got 2", "[R2] t=2 got 1", "[R2] t=3 got 3"]


def test_oversized_messages_are_reported(make_hub, lines, caplog):
    script = """
function init() {}
function step() { neighbors.broadcast("big", "0123456789012345678901234567890123456789") }
"""
    hub = make_hub(comm_range=1.5, channel=ChannelModel(budget=40))
    hub.spawn([1, 2], script)
    near = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    with caplog.at_level("WARNING", logger="pybuzz.hub"):
        stats = hub.step(near)
    assert stats.oversized == 2 and stats.sent == 0
    assert list(hub.oversized) == [(1, 1, 50, 0), (1, 2, 50, 0)]
    assert "[R1] step 1: message of 50 bytes (kind 0) can never fit the 40-byte packet " \
           "budget: discarded" in caplog.text


# ----------------------------------------------------- robots come and go
STEPS = """
n = 0
seen = -1
function init() {}
function step() { n = n + 1  seen = neighbors.count() }
"""


def test_removing_a_robot_mid_run_leaves_the_rest_running(make_hub):
    hub = make_hub(comm_range=10.0)
    vms = hub.spawn([1, 2, 3, 4], STEPS)
    pos = line_positions(4)
    for _ in range(3):
        hub.step(pos)
    gone = hub.remove(3)
    assert gone is vms[2] and hub.ids == [1, 2, 4] and 3 not in hub
    for _ in range(3):
        hub.step(np.delete(pos, 2, axis=0))
    assert [vm.globals["n"] for vm in vms] == [6, 6, 3, 6]
    assert [vm.globals["seen"] for vm in vms] == [2, 2, 3, 2]
    hub.add(gone, init=False)
    hub.step(pos[[0, 1, 3, 2]])
    assert [vm.globals["n"] for vm in vms] == [7, 7, 4, 7]
    assert [vm.globals["seen"] for vm in vms] == [3, 3, 3, 3]


def test_messages_in_flight_to_a_removed_robot_are_dropped(make_hub):
    hub = make_hub(comm_range=10.0)
    hub.spawn([1, 2, 3], COUNTER)
    pos = line_positions(3)
    hub.step(pos)
    hub.remove(2)
    stats = hub.step(np.delete(pos, 1, axis=0))
    assert (stats.delivered, stats.dropped) == (4, 2)


FAILING = """
t = 0
function init() { neighbors.listen("x", function(topic, value, sender) { if (id == 3) nothere() }) }
function step() {
  t = t + 1
  if (id == 2 and t == 3) undefined_function()
  if (id == 1 and t == 4) neighbors.broadcast("x", 1)
}
"""


def test_a_failing_vm_is_isolated_and_reported(make_hub, caplog):
    hub = make_hub(comm_range=10.0)
    vms = hub.spawn([1, 2, 3, 4], FAILING)
    pos = line_positions(4)
    with caplog.at_level("ERROR", logger="pybuzz.hub"):
        for _ in range(7):
            hub.step(pos)
    assert [vm.globals["t"] for vm in vms] == [7, 3, 4, 7]
    assert [(e.step, e.robot_id, e.stage) for e in hub.errors] == [
        (3, 2, "step"), (5, 3, "process_in")]
    assert isinstance(hub.errors[0].error, pybuzz.BuzzTypeError)
    assert hub.errors[0].error.message == ("type mismatch: expected closure, got nil "
                                           "('undefined_function' is not defined)")
    assert hub.errors[1].error.message == ("type mismatch: expected closure, got nil "
                                           "('nothere' is not defined)")
    assert hub.failed == [2, 3]
    assert hub.stats.active == 2
    assert "[R2] step 3 (step): " in caplog.text


def test_missing_init_is_an_error_as_in_robot_hosts(make_hub):
    hub = make_hub(comm_range=1.0)
    hub.spawn([5], "function step() {}")
    assert [(e.step, e.robot_id, e.stage, e.error.message) for e in hub.errors] == [
        (0, 5, "init", "type mismatch: cannot find function 'init()'")]
    hub.step(np.zeros((1, 3)))
    assert hub.failed == [5]


def test_add_rejects_duplicate_ids_and_unloaded_vms(make_hub):
    hub = make_hub()
    hub.spawn([1], STEPS)
    with pytest.raises(ValueError, match="robot id 1 is already in the hub"):
        hub.add(pybuzz.BuzzVM(robot_id=1, script=STEPS))
    with pytest.raises(ValueError, match="script loaded"):
        hub.add(pybuzz.BuzzVM(robot_id=2))
    with pytest.raises(ValueError, match=r"positions must have shape \(1, 3\)"):
        hub.step(np.zeros((2, 3)))


# --------------------------------------------------- reference examples
EX16 = """
grp = swarm.create(5)
step_no = 0
function init() {
  grp.select(id != 2)
  neighbors.listen("ping", function(topic, value, sender) {
    log("heard ", topic, "=", value, " from ", sender)
  })
}
function step() {
  step_no = step_no + 1
  if (step_no == 1 and id == 1) neighbors.broadcast("ping", 11)
  if (step_no == 3) grp.exec(function() {
    log("kin ", neighbors.kin().count(), " nonkin ", neighbors.nonkin().count(), " all ", neighbors.count())
  })
}
"""

EX17 = """
board = stigmergy.create(1)
t = 0
function init() {
  if (id == 3) board.put("leader", id)
}
function step() {
  t = t + 1
  if (t == 1 and id == 1) board.put("task", "explore")
  if (t == 4) log("leader=", board.get("leader"), " task=", board.get("task"), " size=", board.size())
}
"""

EX26 = """
tally = stigmergy.create(3)
t = 0
function init() { tally.put(id, id * 10) }
function step() {
  t = t + 1
  if (t == 2) {
    var total = tally.reduce(function(key, value, writer, acc) { return acc + value }, 0)
    var writers = tally.map(function(key, value, writer) { return writer })
    log("entries=", tally.size(), " total=", total, " writer of key 3=", writers[3])
  }
}
"""


@pytest.mark.parametrize("script,expected", [
    (EX16, ["[R2] heard ping=11 from 1",
            "[R3] heard ping=11 from 1",
            "[R1] kin 1 nonkin 1 all 2",
            "[R3] kin 1 nonkin 1 all 2"]),
    (EX17, ["[R1] leader=3 task=explore size=2",
            "[R2] leader=3 task=explore size=2",
            "[R3] leader=3 task=explore size=2"]),
    (EX26, ["[R1] entries=3 total=60 writer of key 3=3",
            "[R2] entries=3 total=60 writer of key 3=3",
            "[R3] entries=3 total=60 writer of key 3=3"]),
], ids=["ex16", "ex17", "ex26"])
def test_reference_multi_robot_examples(make_hub, lines, script, expected):
    hub = make_hub(comm_range=1.5)
    hub.spawn([1, 2, 3], script)
    for _ in range(6):
        hub.step(MUTUAL3)
    assert lines.lines == expected
    assert hub.errors == []


def test_default_log_prefixes_robot_id(capsys):
    hub = pybuzz.CommHub(comm_range=1.0)
    hub.spawn([7], 'function init() { log("hello ", id) }\nfunction step() {}')
    hub.close()
    assert capsys.readouterr().out == "[R7] hello 7\n"


def test_users_vms_can_be_added(lines):
    hub = pybuzz.CommHub(comm_range=1.5)
    vms = [pybuzz.BuzzVM(robot_id=i, script=HEARD, log=lambda line, i=i: lines(i, line))
           for i in range(3)]
    for vm in vms:
        hub.add(vm)
    for _ in range(2):
        hub.step(line_positions(3))
    assert [dict(vm.globals["heard"]) for vm in vms] == [{1: 10}, {0: 0, 2: 20}, {1: 10}]


def test_a_vm_closed_by_its_owner_is_reported_not_crashed(make_hub):
    hub = make_hub(comm_range=10.0)
    vms = hub.spawn([1, 2, 3], STEPS)
    pos = line_positions(3)
    hub.step(pos)
    vms[1].close()
    hub.step(pos)
    hub.step(pos)
    assert [(e.step, e.robot_id, e.stage, e.error.message) for e in hub.errors] == [
        (2, 2, "neighbors", "invalid state: the VM is closed")]
    assert [vms[0].globals["n"], vms[2].globals["n"]] == [3, 3]
    assert vms[0].globals["seen"] == 2      # the body is still there


ORDER = """
t = 0
function init() {
  neighbors.listen("o", function(topic, value, sender) { if (id == 0) log("from ", sender) })
}
function step() {
  t = t + 1
  if (t == 1) neighbors.broadcast("o", id)
  if (t == 2 and id == 0) {
    neighbors.foreach(function(rid, data) { log("nbr ", rid, " ", data.distance) })
  }
}
"""


def test_reference_orders_of_neighbours_and_senders(make_hub, lines):
    ids = [0, 1, 3, 21, 40, 11]
    pos = np.zeros((6, 3))
    pos[:, 0] = [0.0, 0.1, 0.3, 0.21, 0.4, 0.11]
    hub = make_hub(comm_range=1.0)
    hub.spawn(ids, ORDER)
    hub.step(pos)
    hub.step(pos)
    # senders by (id mod 20), ties in queueing order (the hub queues by id);
    # neighbours.poses iterates bucket id mod 10, then insertion (id) order
    assert lines.lines == [
        "[R0] from 40", "[R0] from 1", "[R0] from 21", "[R0] from 3", "[R0] from 11",
        "[R0] nbr 40 0.400000", "[R0] nbr 1 0.100000", "[R0] nbr 11 0.110000",
        "[R0] nbr 21 0.210000", "[R0] nbr 3 0.300000"]


def test_oversized_warnings_are_capped_per_step(make_hub, caplog):
    script = 'function init() {}\nfunction step() { neighbors.broadcast("big", "0123456789012345678901234567890123456789") }'
    hub = make_hub(comm_range=1.5, channel=ChannelModel(budget=40))
    hub.spawn(range(13), script)
    with caplog.at_level("WARNING", logger="pybuzz.hub"):
        stats = hub.step(np.zeros((13, 3)))
    assert stats.oversized == 13 and len(hub.oversized) == 13
    msgs = [r.getMessage() for r in caplog.records]
    assert len(msgs) == 11 and msgs[-1] == "step 1: 3 more oversized messages discarded"
