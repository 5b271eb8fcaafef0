"""Random and mutated message bytes fed to a VM through the hub: errors only, no crash."""
from __future__ import annotations

import pytest

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import pybuzz
from pybuzz._bvm import BuzzModule
from pybuzz.compiler import compile_source

pytestmark = [pytest.mark.fuzz]

RECEIVER = BuzzModule(compile_source("""
v = stigmergy.create(7)
s = swarm.create(2)
got = 0
function init() {
  s.join()
  neighbors.listen("temp", function(topic, value, sender) { got = got + 1  last = value })
  neighbors.listen("t", function(topic, value, sender) { got = got + 1  last = value })
}
function step() {
  x = v.get("a")
  s.exec(function() { k = neighbors.kin().count() })
  n = v.size()
}
""", filename="receiver.bzz"))

SENDER = """
v = stigmergy.create(7)
s = swarm.create(2)
t = 0
function init() { s.join() }
function step() {
  t = t + 1
  neighbors.broadcast("t", {.a = 1, .b = {.0 = 1.5, .1 = -2.25, .2 = "x"}, .c = nil})
  neighbors.broadcast("temp", -7)
  v.put("a", {.n = 3})
  v.put(1.5, "f")
  x = v.get("zz")
  if (t % 2 == 0) s.join() else s.leave()
}
"""

#: reference examples (6.5.2) and a few hand-made ones
REFERENCE = [
    bytes.fromhex("000300047465 6d7001 0000000a".replace(" ", "")),
    bytes.fromhex("0200070300016101000000640001 0001".replace(" ", "")),
    bytes.fromhex("040002"),
    bytes.fromhex("050002"),
    bytes.fromhex("01000200020003"),
    bytes.fromhex("0300070300017a00 00000000".replace(" ", "")),
]


def _captured() -> list[bytes]:
    hub = pybuzz.CommHub(comm_range=1.0)
    hub.spawn([9], SENDER)
    msgs: list[bytes] = []
    for _ in range(11):
        hub.step(np.zeros((1, 3)))
        msgs.extend(hub.sent_messages(9))
    hub.close()
    assert {m[0] for m in msgs} == {0, 1, 2, 3, 4, 5}
    return msgs


VALID = REFERENCE + _captured()


def _feed(messages: list[tuple[int, bytes]], steps: int = 2) -> pybuzz.CommHub:
    hub = pybuzz.CommHub(comm_range=1.0, log=lambda rid, line: None)
    hub.spawn([1], RECEIVER)
    for sender, msg in messages:
        hub.inject(1, sender, msg)
    for _ in range(steps):
        hub.step(np.zeros((1, 3)))
    return hub


def _check(hub: pybuzz.CommHub, n_injected: int) -> None:
    for err in hub.errors:
        assert isinstance(err.error, pybuzz.BuzzError), err
    assert 0 <= hub.totals.rejected <= n_injected
    if not hub.failed:
        vm = hub[1]
        assert vm.state in ("ready", "done")
        assert isinstance(vm.globals["got"], int)
    hub.close()


def test_valid_messages_are_accepted():
    hub = _feed([(2, m) for m in VALID])
    assert hub.errors == [] and hub.totals.rejected == 0
    assert hub[1].globals["got"] >= 2
    hub.close()


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 0xFFFF), st.binary(max_size=80)), max_size=10))
def test_random_bytes(messages):
    _check(_feed(messages), len(messages))


@settings(max_examples=60, deadline=None)
@given(st.integers(6, 255), st.binary(max_size=40))
def test_unknown_kinds_are_rejected(kind, rest):
    hub = _feed([(3, bytes([kind]) + rest)], steps=1)
    assert hub.errors == [] and hub.totals.rejected == 1
    hub.close()


@st.composite
def mutated(draw):
    msg = bytearray(draw(st.sampled_from(VALID)))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "set", "cut", "insert", "dup"]))
        if op == "flip" and msg:
            i = draw(st.integers(0, len(msg) - 1))
            msg[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set" and msg:
            msg[draw(st.integers(0, len(msg) - 1))] = draw(st.sampled_from([0, 1, 0x7F, 0x80, 0xFF]))
        elif op == "cut" and msg:
            del msg[draw(st.integers(0, len(msg) - 1)):]
        elif op == "insert":
            msg.insert(draw(st.integers(0, len(msg))), draw(st.integers(0, 255)))
        else:
            msg.extend(bytes(msg))
    return draw(st.integers(0, 0xFFFF)), bytes(msg)


@settings(max_examples=250, deadline=None)
@given(st.lists(mutated(), min_size=1, max_size=8))
def test_mutated_messages(messages):
    _check(_feed(messages, steps=3), len(messages))
