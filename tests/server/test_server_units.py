"""The server's small parts on their own: settings, pacing, the command channel, the lease."""

from __future__ import annotations

import argparse
import time

import numpy as np
import pytest

from server.channel import CommandChannel
from server.lease import Lease, LeaseError
from server.loop import Pacer
from server.routes.runs import path_like
from server.routes.teleop import SendClock
from server.services import uvms_error_loc
from server.settings import Settings
from uvms import ConfigError


def test_settings_precedence_cli_over_environment_over_default(tmp_path) -> None:
    env = {
        "UVMS_PORT": "9001",
        "UVMS_VISER_PORT": "9002",
        "UVMS_CONTROL_PERIOD": "0.002",
        "UVMS_RUNS_DIR": str(tmp_path),
    }
    args = argparse.Namespace(host=None, port=9100, viser_port=None, model=None, duration=5.0)
    s = Settings.from_sources(args, env)
    assert (s.port, s.viser_port, s.control_period, s.runs_dir) == (9100, 9002, 0.002, tmp_path)
    assert s.host == "127.0.0.1" and s.deadman == 0.3
    with pytest.raises(ConfigError, match="UVMS_CONTROL_PERIOD"):
        Settings.from_sources(None, {"UVMS_CONTROL_PERIOD": "0.0001"})
    with pytest.raises(ConfigError, match="--port"):
        Settings.from_sources(argparse.Namespace(port=70000), {})


def test_settings_read_every_variable_and_the_flags_show_their_defaults() -> None:
    from server.settings import add_arguments

    s = Settings.from_sources(None, {"UVMS_VISER": "0", "UVMS_ALLOWED_HOSTS": "a.example, b.example", "UVMS_MODEL": ""})
    assert s.viser is False and s.allowed_hosts == ("a.example", "b.example") and s.model is None
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert all(v is None for v in vars(parser.parse_args([])).values())  # not given: the environment may win
    assert "(default 8000, env UVMS_PORT)" in " ".join(parser.format_help().split())


def test_pacer_keeps_the_schedule_and_resyncs_instead_of_bursting() -> None:
    p = Pacer(0.01, max_lag=0.02)
    p._deadline = time.perf_counter() - 0.015  # late, but within max_lag: kept, the next is due at once
    p.start_tick()
    assert (p.late, p.overruns) == (1, 0) and p.remaining() < 0
    p._deadline = time.perf_counter() - 1.0  # a stall: written off, the next tick is a period away
    p.start_tick()
    assert p.overruns == 1 and 0.0 < p.remaining() <= 0.01
    unpaced = Pacer(None)
    unpaced.start_tick()
    assert unpaced.remaining() == 0.0


def test_channel_latest_wins_and_deadman() -> None:
    ch = CommandChannel(deadman=0.05)
    assert not np.any(ch.take(time.perf_counter())[0])
    ch.put(np.ones(6), "world", seq=1)
    ch.put(2 * np.ones(6), "vehicle", seq=2)
    twist, frame, seq = ch.take(time.perf_counter())
    assert twist[0] == 2.0 and frame == "vehicle" and seq == 2
    twist, _, seq = ch.take(time.perf_counter() + 0.1)
    assert not np.any(twist) and seq == 2  # expired, still telling which command was last
    ch.stop()
    assert ch.take(time.perf_counter())[2] is None
    # stamped with its sending: the deadman counts from there, not from its (later) arrival
    ch.put(np.ones(6), "world", seq=3, arrival=10.0, sent=9.98)
    assert ch.take(10.02)[0][0] == 1.0
    twist, _, seq = ch.take(10.04)  # 0.04 s after its arrival, 0.06 s after its sending: dead
    assert not np.any(twist) and seq == 3
    ch.put(np.ones(6), "world", seq=4, arrival=10.0, sent=10.5)  # never later than its arrival
    assert ch.take(10.04)[0][0] == 1.0 and not np.any(ch.take(10.06)[0])


def test_send_clock_ages_a_message_from_its_sending() -> None:
    clock = SendClock()
    offset = 1000.0  # the server's clock minus the client's
    # a steady stream, 1-3 ms in transit: each is dated back by its delay beyond the quickest
    close = {"abs": 1e-9}
    # a steady stream, 1-3 ms in transit: each is dated at its sending plus the quickest transit
    # (the first alone: at its arrival)
    for i, (transit, quickest) in enumerate([(0.003, 0.003), (0.001, 0.001), (0.002, 0.001), (0.001, 0.001)]):
        sent = 5.0 + 0.03 * i
        assert clock.sent(sent, sent + offset + transit) == pytest.approx(sent + offset + quickest, **close)
    # one that sat queued for a second: dated back by that second
    assert clock.sent(6.0, 6.0 + offset + 1.0) == pytest.approx(6.0 + offset + 0.001, **close)
    # a quicker one lowers the estimate; a stamp can never put the sending after the arrival
    assert clock.sent(6.1, 6.1 + offset + 0.0005) == pytest.approx(6.1 + offset + 0.0005, **close)
    assert clock.sent(6.2, 6.2 + offset + 0.0007) == pytest.approx(6.2 + offset + 0.0005, **close)
    assert clock.sent(6.3, 6.3 + offset - 0.5) == 6.3 + offset - 0.5  # its stamp says later: its arrival
    # a route that became slower for good: it reads as queued, until the quicker stamps are older
    # than the window; then its transit is the quickest again
    late = 0.5
    assert clock.sent(10.0, 10.0 + offset + late) == pytest.approx(10.0 + offset - 0.5, **close)
    t = 6.3 + SendClock.WINDOW  # the quickest stamp (6.3's) was received a window and a second before
    assert clock.sent(t, t + offset + late) == t + offset + late


def test_channel_actions_run_in_order_and_report_errors() -> None:
    ch = CommandChannel(deadman=1.0)
    calls: list[int] = []
    a = ch.submit(lambda: calls.append(1) or "a")
    b = ch.submit(lambda: 1 / 0)
    c = ch.submit(lambda: calls.append(3))
    c.cancel()
    assert ch.wake.is_set() and ch.run_actions() == 3
    assert a.result() == "a" and isinstance(b.exception(), ZeroDivisionError) and calls == [1]


def test_lease_claim_force_release_and_notification() -> None:
    lease = Lease()
    token, displaced = lease.claim("alice")
    assert displaced is None
    told: list[str] = []
    lease.attach(token, told.append)
    with pytest.raises(LeaseError) as held:
        lease.claim("bob")
    assert held.value.status == 409
    new, displaced = lease.claim("bob", force=True)
    assert displaced == "alice" and told and "bob" in told[0]
    with pytest.raises(LeaseError) as revoked:
        lease.check(token)
    assert revoked.value.status == 403 and "bob" in str(revoked.value)
    with pytest.raises(LeaseError) as unknown:
        lease.check("whatever")
    assert unknown.value.status == 403
    lease.release(new)
    assert lease.status().pilot is None


def test_library_locations_become_api_locations_and_paths_are_found() -> None:
    loc, msg = uvms_error_loc(ConfigError("expected a number > 0.0", loc=("control", "smc", "lambda")), ["body"])
    assert loc == ["body", "smc", "lambda"] and msg == "expected a number > 0.0"
    assert uvms_error_loc(ConfigError("something odd happened"), ["body"]) == (["body"], "something odd happened")
    assert path_like({"input": {"file": "waypoints.csv"}, "x": [1, 2]}, ["o"]) is None
    assert path_like({"input": {"files": ["a.csv", "../b.csv"]}}, ["o"]) == ["o", "input", "files", 1]
    assert path_like({"model": "/etc/passwd"}, ["o"]) == ["o", "model"]
    assert path_like({"m": "C:\\x"}, ["o"]) == ["o", "m"]


def test_lease_refuses_any_text_as_a_token() -> None:
    lease = Lease()
    token, _ = lease.claim("alice")
    for bad in ("é" * 10, "\ud800", "", token + "x"):  # found by schemathesis: non-ASCII raised TypeError
        with pytest.raises(LeaseError) as refused:
            lease.check(bad)
        assert refused.value.status == 403
        assert lease.status(bad).yours is False
    lease.check(token)


def test_stream_pacer_keeps_the_rate_and_sends_news_at_once() -> None:
    from server.state import StreamPacer

    p = StreamPacer(50.0, now=0.0)  # a full bucket of three
    assert p.wait(urgent=False, now=0.0) == 0.0
    p.sent(now=0.0)
    # routine states wait for a full bucket (two tokens stay in reserve) ...
    assert p.wait(urgent=False, now=0.0) == pytest.approx(0.02)
    # ... states with news go out on the reserve at once, two of them
    for _ in range(2):
        assert p.wait(urgent=True, now=0.0) == 0.0
        p.sent(now=0.0)
    assert p.wait(urgent=True, now=0.0) == pytest.approx(0.02)
    # on average no more than the rate, whatever the mix: 1000 tries over 1 s
    sent = 0
    for i in range(1000):
        now = i / 1000
        if p.wait(urgent=i % 3 == 0, now=now) == 0.0:
            p.sent(now=now)
            sent += 1
    assert sent <= 50 + 3


def test_the_served_socket_sends_without_nagles_delay() -> None:
    """Connections accepted on ``uvms serve``'s socket have TCP_NODELAY (asyncio sets it only for proto TCP).

    Without it a state message's last segment waited for the client's delayed ACK: the 20-30 ms
    tail of the command-to-state latency (``uvms bench server``).
    """
    import asyncio
    import socket

    from server.main import bind

    async def accepted_nodelay() -> int:
        seen: asyncio.Future[int] = asyncio.get_running_loop().create_future()

        def connected(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            sock = writer.get_extra_info("socket")
            seen.set_result(sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))
            writer.close()

        listener = bind("127.0.0.1", 0)
        server = await asyncio.start_server(connected, sock=listener)
        _, writer = await asyncio.open_connection("127.0.0.1", listener.getsockname()[1])
        try:
            return await asyncio.wait_for(seen, 10.0)
        finally:
            writer.close()
            server.close()

    assert asyncio.run(accepted_nodelay()) != 0
