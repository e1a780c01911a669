"""The emulated rig (issue 18, item 2), driven byte for byte over real sockets: saturation, the
watchdog, the arm limit, one host at a time, garbage dropped, CRC errors flagged, latency,
seeded losses and corruption, and its log, checked from the outside."""

import re
import select
import signal
import socket
import subprocess
import sys
import time

import pytest

from rip_gym.rig import protocol as p
from rip_gym.rig.emulator import REFUSED_BUSY, EmulatorSettings, start_emulator
from said import said_lines

CONFIG = p.Config(period_us=5000, watchdog_us=50_000, torque_limit=0.4, counts_per_rev=(1024, 1024))


class Host:
    """A host over a raw socket: frames out, STATEs in."""

    def __init__(self, url):
        host, _, port = url.removeprefix("socket://").rpartition(":")
        self.sock = socket.create_connection((host, int(port)), timeout=2.0)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.parser, self.seq = p.Parser(), 0

    def send(self, kind, payload=b""):
        self.seq += 1
        self.sock.sendall(p.encode(kind, self.seq, payload))
        return self.seq

    def frames(self, wait=0.05, until=None):
        """The frames that arrive within `wait` s, or up to the STATE that echoes `until`."""
        self.sock.settimeout(wait)
        got = []
        try:
            while data := self.sock.recv(4096):
                got += self.parser.feed(data)
                if until is not None and any(p.decode_state(f).echo == until for f in got):
                    break
        except TimeoutError:
            pass
        return got

    def ask(self, kind, payload=b""):
        """Send a frame and return the STATE that answers it."""
        seq = self.send(kind, payload)
        for frame in self.frames(until=seq):
            if p.decode_state(frame).echo == seq:
                return p.decode_state(frame)
        raise AssertionError(f"no STATE answered frame {seq}")

    def command(self, torque):
        return self.ask(p.Message.COMMAND, p.command_payload(torque))


def after_a_tick(host, state):
    """The first STATE of a tick after `state`'s: what that tick applied. A sleep of a tick cannot
    promise one on a loaded machine; a tick after the answer to a command comes after the command."""
    deadline = time.perf_counter() + 10.0
    while (later := host.ask(p.Message.PING)).device_us <= state.device_us:
        assert time.perf_counter() < deadline, "the emulator did not tick in 10 s"
        time.sleep(0.001)
    return later


def served(url, data):
    """A host that sent `data` and what the emulator answered, once the emulator serves it: until
    it has seen the host before hang up (at once, or later on a loaded machine) it refuses one."""
    deadline = time.perf_counter() + 10.0
    while True:
        host = Host(url)
        host.sock.sendall(data)
        said = host.sock.recv(200)
        if said != REFUSED_BUSY or time.perf_counter() > deadline:
            return host, said
        host.sock.close()
        time.sleep(0.01)


def config(counts):
    return p.config_payload(p.Config(5000, 50_000, 0.4, (counts, 1024)))


@pytest.fixture()
def rig(start_rig):
    return start_rig(env={"arm_limit": 0.3})


def test_it_answers_every_frame_and_saturates_the_torque(rig):
    host = Host(rig.url)
    first = host.ask(p.Message.PING)
    assert first.counts == (0, 0) and first.torque == 0.0 and first.flags & p.Flag.WATCHDOG  # no command yet
    assert (sent := host.command(2.0)).flags == p.Flag(0)
    state = after_a_tick(host, sent)
    assert state.torque == pytest.approx(0.45) and state.device_us > first.device_us  # the device's own limit
    assert host.ask(p.Message.CONFIG, config(1024)).flags == 0
    applied = after_a_tick(host, host.command(-2.0))  # applied from the next tick on
    assert applied.torque == pytest.approx(-0.4, abs=1e-6)  # CONFIG's lower limit
    refused = host.ask(p.Message.CONFIG, config(2048))
    assert refused.flags & p.Flag.REFUSED


def test_the_watchdog_stops_the_torque_and_says_so(rig, stopped_log):
    host = Host(rig.url)
    state = host.command(0.1)
    deadline = time.perf_counter() + 10.0
    while not (state := after_a_tick(host, state)).flags & p.Flag.WATCHDOG:
        assert time.perf_counter() < deadline, "no WATCHDOG in 10 s"
    rows = stopped_log(rig)
    on = [r for r in rows if r["torque"] == pytest.approx(0.1)]
    after = [r for r in rows if r["t"] > on[-1]["t"]]
    assert after[0]["torque"] == 0.0 and after[0]["flags"] == p.Flag.WATCHDOG
    # 50 ms after the command arrived, on the device's clock: that is after the tick before the
    # first that applied it, and no later than that first tick ran (its t + lateness: a loaded
    # machine runs ticks late, and a late one applies what came before it ran)
    assert 0.05 - 0.001 <= after[0]["t"] - on[0]["t"] <= 0.05 + 0.001 + on[0]["lateness"] + 1e-6


def test_beyond_the_arm_limit_only_a_torque_back_passes(rig):
    host = Host(rig.url)
    deadline = time.perf_counter() + 10.0
    while not (state := host.command(0.45)).flags & p.Flag.LIMIT:
        assert time.perf_counter() < deadline, "the arm never reached its limit"
        time.sleep(0.005)
    assert state.torque == 0.0 and abs(state.counts[0]) >= 0.3 / (2 * 3.14159265 / 1024) - 1
    assert after_a_tick(host, host.command(-0.45)).torque == pytest.approx(-0.45)
    assert host.ask(p.Message.ZERO).counts == (0, 0)


def test_one_host_at_a_time_and_garbage_is_dropped(rig):
    first = Host(rig.url)
    sent = first.command(0.05)
    second = Host(rig.url)
    third = Host(rig.url)  # its answer proves the emulator looped with the second refused and quiet
    third.send(p.Message.PING)
    assert third.sock.recv(200) == REFUSED_BUSY
    # told why only once it sends: a host opening its serial port throws away what came before
    assert select.select([second.sock], [], [], 0.0)[0] == []
    second.send(p.Message.PING)
    assert second.sock.recv(200) == b"rip-gym emulator: refused: another host controls this rig\n"
    assert after_a_tick(first, sent).torque == pytest.approx(0.05)  # the first keeps control
    first.sock.close()
    _, said = served(rig.url, b"\x00" * 300)
    assert re.fullmatch(rb"rip-gym emulator: dropped: \d+ bytes that make no frame\n", said)
    assert Host(rig.url).ask(p.Message.PING).echo == 1  # and the next one is served


def test_a_bad_crc_is_flagged_in_the_next_state(rig):
    host = Host(rig.url)
    frame = bytearray(p.encode_command(5, 0.2))
    frame[-1] ^= 0xFF
    host.sock.sendall(bytes(frame))
    state = host.ask(p.Message.PING)
    assert state.flags & p.Flag.CRC and state.torque == 0.0  # dropped: not applied
    assert not host.ask(p.Message.PING).flags & p.Flag.CRC  # an event: said once


def test_a_command_more_than_one_and_a_half_periods_after_the_last_is_late_once(rig):
    host = Host(rig.url)
    assert not host.ask(p.Message.CONFIG, config(1024)).flags & p.Flag.REFUSED  # a period of 5 ms
    assert not host.command(0.1).flags & p.Flag.LATE  # the first command
    time.sleep(0.3)
    late, next_one = host.seq + 1, host.seq + 2
    host.seq += 2
    host.sock.sendall(p.encode_command(late, 0.1) + p.encode_command(next_one, 0.1))  # the second at once
    states = {s.echo: s for s in map(p.decode_state, host.frames(until=next_one))}
    assert states[late].flags & p.Flag.LATE and not states[next_one].flags & p.Flag.LATE


def lossy_answers(rig, together):
    """50 PINGs to a rig that delays, loses and corrupts, sent `together` (one write: one batch
    for the rig) or one by one, a millisecond apart (many): the answers that came whole, each
    as (the STATE's own number, the PING it echoes), and the count of bad CRCs."""
    host = Host(rig.url)
    start = time.perf_counter()
    if together:
        host.sock.sendall(b"".join(p.encode(p.Message.PING, seq) for seq in range(1, 51)))
    for seq in range(1, 51) if not together else ():
        host.sock.sendall(p.encode(p.Message.PING, seq))
        time.sleep(0.001)
    host.sock.settimeout(1.0)
    got = host.parser.feed(host.sock.recv(4096))
    assert time.perf_counter() - start >= 0.004  # nothing before the latency
    got += host.frames(wait=0.5)
    answers = [(f.seq, p.decode_state(f).echo) for f in got]
    echoes = [echo for _, echo in answers]
    assert echoes == sorted(echoes) and set(echoes) <= set(range(1, 51))  # in order
    return answers, host.parser.bad_crc


def test_latency_losses_and_corruption_are_seeded(start_rig):
    """A lost PING has no answer; a corrupted answer is a bad CRC and a gap in the STATEs'
    numbers (the rig counts what it sends): the same seed loses and corrupts the same ones,
    however the frames were batched on their way; another seed others."""
    lossy = {"latency": 0.004, "jitter": 0.002, "drop": 0.2, "corrupt": 0.2}
    answers, bad_crc = lossy_answers(start_rig(seed=3, **lossy), together=True)
    numbers = [n for n, _ in answers]
    corrupted = set(range(1, numbers[-1])) - set(numbers)
    assert 25 < len(answers) + len(corrupted) < 50 and bad_crc > 0 and corrupted  # some lost, some corrupted
    assert lossy_answers(start_rig(seed=3, **lossy), together=False) == (answers, bad_crc)
    assert lossy_answers(start_rig(seed=4, **lossy), together=True)[0] != answers


def test_what_a_host_sent_before_it_hung_up_still_takes_effect(start_rig, stopped_log):
    rig = start_rig(latency=0.005)
    host = Host(rig.url)
    host.command(0.2)
    host.send(p.Message.COMMAND, p.command_payload(0.0))  # a host's last word: torque 0, then gone
    host.sock.close()
    watcher, _ = served(rig.url, p.encode(p.Message.PING, 1))  # the next host, until the rig shows torque 0
    watcher.seq, deadline = 1, time.perf_counter() + 10.0
    while watcher.ask(p.Message.PING).torque != 0.0:
        assert time.perf_counter() < deadline, "the torque stayed on for 10 s"
    rows = stopped_log(rig)
    last_on = max(i for i, r in enumerate(rows) if r["torque"] == pytest.approx(0.2))
    stop = rows[last_on + 1]  # the host's torque 0, not the watchdog's
    assert stop["command"] == 0.0 and stop["torque"] == 0.0 and not int(stop["flags"]) & p.Flag.WATCHDOG


def test_another_protocol_version_is_what_the_host_sees(start_rig):
    state_frame = Host(start_rig(version=2).url)
    state_frame.send(p.Message.PING)
    frame = state_frame.frames()[0]
    with pytest.raises(p.ProtocolError, match="device speaks protocol version 2, this host version 1"):
        p.decode_state(frame)


def test_bad_settings_are_refused_before_it_starts():
    with pytest.raises(ValueError, match="drop is a rate of frames and must be in"):
        EmulatorSettings(drop=1.0)
    with pytest.raises(ValueError, match=r"socket://HOST:PORT"):
        EmulatorSettings(listen="serial:///dev/ttyACM0")
    with pytest.raises(ValueError, match="unknown env keyword"):
        start_emulator(env={"nope": 1})


def test_the_command_line_serves_until_ctrl_c_and_writes_its_log(tmp_path):
    log = tmp_path / "emulator.csv"
    argv = [sys.executable, "-m", "rip_gym.cli.main", "rig", "emulate", "--log", str(log), "--env", "arm_limit=3"]
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    try:
        url = process.stdout.readline().removeprefix("listening on ").partition(" clock ")[0]
        assert url.startswith("socket://127.0.0.1:")  # loopback unless told otherwise
        assert Host(url).ask(p.Message.PING).counts == (0, 0)
        process.send_signal(signal.SIGINT)
        assert process.wait(30) == 0
    finally:
        process.kill()
        process.wait()
    assert log.read_text().startswith("t,torque,command,") and not list(tmp_path.glob(".*.tmp"))


def test_the_command_line_serves_and_a_taken_port_is_one_line(start_rig):
    rig = start_rig()
    port = rig.url.rpartition(":")[2]
    listen = f"socket://127.0.0.1:{port}"
    out = subprocess.run([sys.executable, "-m", "rip_gym.cli.main", "rig", "emulate", "--listen", listen],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert out.returncode == 2 and len(said_lines(out.stderr)) == 1
    assert f"cannot listen on socket://127.0.0.1:{port}: the port is taken" in out.stderr
