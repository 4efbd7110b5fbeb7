"""The emulator's device rules as invariants, on the Device alone (no link, no clock)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from smaweb.engine.params import Params
from smaweb.rig import protocol as pr
from smaweb.rig.emulator import WATCHDOG_S, Device

TS = 0.005  # loop.ts_s
LIMIT_A = 0.45  # the emulator's default --limit-a

# per period: no command, or one command (enable flag, set-point up to 1 A) at some offset
period = st.one_of(
    st.none(),
    st.tuples(st.booleans(), st.integers(0, 1_000_000), st.floats(0.0, 0.99 * TS)),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(period, min_size=1, max_size=120))
def test_clamp_and_watchdog_hold_on_any_command_stream(periods):
    dev = Device(Params(), LIMIT_A)
    now, seq, last_cmd = 0.0, 0, None
    dev.on_message(pr.Hello(pr.VERSION, 1), now)
    for k, cmd in enumerate(periods):
        if cmd is not None:
            enable, ua, offset = cmd
            seq += 1
            dev.on_message(pr.CurrentCommand(seq, pr.ENABLE if enable else 0, ua), now + offset)
            last_cmd = k * TS + offset
        now += TS
        tel = dev.tick(now)
        # device rule 2: never more than the device's own limit, whatever was asked
        assert tel.current_ua <= round(LIMIT_A * 1e6)
        # device rule 1: checked at each period start, so off within one period after 50 ms
        if last_cmd is None or (k + 1) * TS - last_cmd > WATCHDOG_S + TS:
            assert tel.current_ua == 0
        if tel.status & pr.ST_WATCHDOG:
            assert tel.current_ua == 0


def test_hello_turns_the_current_off():
    dev = Device(Params(), LIMIT_A)
    dev.on_message(pr.Hello(pr.VERSION, 1), 0.0)
    dev.on_message(pr.CurrentCommand(1, pr.ENABLE, 300_000), 0.001)
    assert dev.tick(TS).current_ua == 300_000
    ack = dev.on_message(pr.Hello(pr.VERSION, 2), TS + 0.001)  # a new session
    assert isinstance(ack, pr.HelloAck) and ack.nonce == 2
    assert dev.tick(2 * TS).current_ua == 0
