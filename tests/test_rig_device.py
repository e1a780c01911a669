"""The host's side of a rig (issue 18, item 1), against the emulated rig over real sockets: torque 0
on close, on an exception and on SIGINT/SIGTERM (seen in the emulator's log), a silent device
raises within its timeout, a refusing one says why, URLs by scheme, and a plugin device found
through a real entry point."""

import os
import pathlib
import select
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
import tty

import pytest

import rip_gym
from rip_gym.rig.device import DeviceConfig, ProtocolDevice, make_device
from rip_gym.rig import protocol as p
from rip_gym.rig.protocol import Flag, RigError
from terminal import default_sigint

# The host sets a long watchdog, so that a stall of a loaded machine (50 ms without a command)
# cannot stop the torque before the host does: the stop the log shows is the host's.
HOST = """
import sys, time
from rip_gym.rig.device import DeviceConfig, make_device

with make_device(sys.argv[1], DeviceConfig(watchdog=1.0)) as device:
    device.write(0.2)
    device.read()
    print("ready", flush=True)
    for _ in range(2000):
        device.write(0.2)
        device.read()
        time.sleep(0.005)
    raise RuntimeError("a bug in the loop")
"""


def assert_the_host_stopped_it(rows, torque):
    """The tick after the last one at `torque` applies the host's command 0, not the watchdog's."""
    last_on = max(i for i, r in enumerate(rows) if r["torque"] == pytest.approx(torque))
    stop = rows[last_on + 1]
    assert stop["torque"] == 0.0 and stop["command"] == 0.0 and not int(stop["flags"]) & Flag.WATCHDOG


def test_open_read_write_zero_close(start_rig, tmp_path, stopped_log):
    rig = start_rig()
    with make_device(rig.url, DeviceConfig(watchdog=1.0)) as device:  # a loaded machine's stall: not the watchdog
        assert isinstance(device, ProtocolDevice)
        first = device.read()
        assert first.counts == (0, 0) and 0 < first.round_trip < 0.1
        device.write(0.3)
        time.sleep(0.03)
        deadline = time.perf_counter() + 10.0
        while (moved := device.read()).counts[0] == 0:  # the ticks since may be late on a loaded machine
            assert time.perf_counter() < deadline, "the arm did not move in 10 s"
        assert moved.torque == pytest.approx(0.3) and moved.counts[0] > 0
        assert moved.device_us > first.device_us
        assert device.zero_encoders().counts == (0, 0)
    assert_the_host_stopped_it(stopped_log(rig), 0.3)  # close sent torque 0


@pytest.mark.parametrize("how", ["exception", "SIGINT", "SIGTERM"])
def test_torque_0_on_an_exception_and_on_signals(start_rig, tmp_path, how, stopped_log):
    rig = start_rig()
    script = tmp_path / "host.py"
    script.write_text(HOST.replace("range(2000)", "range(20)" if how == "exception" else "range(2000)"))
    # A shell's background job (CI's, maybe) ignores Ctrl-C, and a child inherits that.
    host = subprocess.Popen([sys.executable, str(script), rig.url], stdout=subprocess.PIPE, preexec_fn=default_sigint)
    try:
        assert host.stdout.readline() == b"ready\n"
        if how != "exception":
            time.sleep(0.05)
            host.send_signal(getattr(signal, how))
        code = host.wait(10)
    finally:
        host.kill()
        host.wait()
    assert code == {"exception": 1, "SIGINT": 1, "SIGTERM": 143}[how] or (how == "SIGINT" and code == -2)
    assert_the_host_stopped_it(stopped_log(rig), 0.2)


# A script's folder comes first on its path, not the working directory: this package, not
# another installed copy, is the one the host imports.
ROOT = str(pathlib.Path(rip_gym.__file__).parents[1])
THIS_PACKAGE = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [ROOT, os.getenv("PYTHONPATH")]))}

# No `with` and no `finally`: only the SIGINT handler that open() installs can stop the torque.
# A 5 s watchdog, so that the stop is the handler's, whatever the machine's load.
BARE_HOST = """
import sys, time
from rip_gym.rig.device import DeviceConfig, make_device

device = make_device(sys.argv[1], DeviceConfig(watchdog=5.0))
device.open()
device.write(0.2)
device.read()
print("ready", flush=True)
while True:
    device.write(0.2)
    device.read()
    time.sleep(0.005)
"""


def test_sigint_sends_torque_0_from_a_bare_open_loop(start_rig, tmp_path, stopped_log):
    rig = start_rig()
    script = tmp_path / "bare_host.py"
    script.write_text(BARE_HOST)
    argv = [sys.executable, str(script), rig.url]
    host = subprocess.Popen(argv, stdout=subprocess.PIPE, preexec_fn=default_sigint, env=THIS_PACKAGE)
    try:
        assert host.stdout.readline() == b"ready\n"
        time.sleep(0.05)
        host.send_signal(signal.SIGINT)
        code = host.wait(10)
    finally:
        host.kill()
        host.wait()
    assert code in (1, -signal.SIGINT)  # KeyboardInterrupt, not a hang
    time.sleep(0.01)  # the rig applies the torque 0 at its next tick
    rows = stopped_log(rig)  # within the watchdog's 5 s of the last command: only the host stops it
    last_on = max(i for i, r in enumerate(rows) if r["torque"] == pytest.approx(0.2))
    assert last_on < len(rows) - 1, "0.2 N·m was still on when the rig stopped: SIGINT sent no torque 0"
    assert_the_host_stopped_it(rows, 0.2)


def test_a_silent_device_gets_torque_0_and_raises_within_its_timeout(start_rig):
    rig = start_rig()
    with make_device(rig.url, DeviceConfig(period=0.005, timeout_periods=4)) as device:
        device.read()
        os.kill(rig.process.pid, signal.SIGSTOP)
        try:
            start = time.perf_counter()
            with pytest.raises(RigError, match=r"did not answer for 20 ms: torque 0 sent"):
                device.read()
            assert time.perf_counter() - start < 0.2  # a few periods, never a hang
        finally:
            os.kill(rig.process.pid, signal.SIGCONT)


def test_a_refusing_device_says_why(start_rig):
    rig = start_rig()
    with make_device(rig.url):
        with pytest.raises(RigError, match="another host controls this rig"):
            make_device(rig.url).open()
    with pytest.raises(RigError, match="refused the configuration"):
        make_device(start_rig().url, DeviceConfig(counts_per_rev=(2048, 1024))).open()


def test_another_protocol_version_is_refused_at_open(start_rig):
    with pytest.raises(RigError, match="device speaks protocol version 2, this host version 1"):
        make_device(start_rig(version=2).url).open()


class Line(threading.Thread):
    """A line between a host and the emulated rig that spoils the answers it is told to: the
    STATEs numbered in `corrupt` (from 1) get a bit flipped, those in `drop` are lost; the rest,
    and all the host sends, pass as they came.

    A spoilt frame whose bytes hold the start bytes again would give the host a second bad CRC
    (a false start inside it); such a frame passes whole and the next one is spoilt instead, so
    that the host's count is :attr:`corrupted` exactly.
    """

    def __init__(self, url, corrupt=(), drop=()):
        super().__init__(daemon=True)
        host, _, port = url.removeprefix("socket://").rpartition(":")
        self.rig = socket.create_connection((host, int(port)))
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.url = f"socket://127.0.0.1:{self.listener.getsockname()[1]}"
        self.corrupt, self.drop, self.done = set(corrupt), set(drop), False
        self.corrupted = self.dropped = 0

    def run(self):
        host, _ = self.listener.accept()
        with host:
            try:
                self._pass(host)
            except OSError:  # the host hung up while an answer was on its way
                pass

    def _pass(self, host):
        parser, n, owed = p.Parser(), 0, 0
        while not self.done:
            ready, _, _ = select.select([host, self.rig], [], [], 0.05)
            if host in ready:
                if not (data := host.recv(4096)):
                    return
                self.rig.sendall(data)
            if self.rig in ready:
                for frame in parser.feed(self.rig.recv(4096)):
                    n += 1
                    data = bytearray(p.encode(frame.kind, frame.seq, frame.payload, frame.version))
                    owed += n in self.corrupt
                    if n in self.drop:
                        self.dropped += 1
                        continue
                    if owed and data.find(p.START, 1) < 0:
                        data[-3] ^= 0x10  # in the payload
                        owed, self.corrupted = owed - 1, self.corrupted + 1
                    host.sendall(data)

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.done = True
        self.join()
        self.rig.close()
        self.listener.close()


def test_crc_errors_are_counted_and_a_lost_answer_asked_again(start_rig):
    """Answers 10, 20, 21 and 30 spoilt and 15, 40 and 41 lost, all to PINGs of the reads (the
    first two answer open's PING and CONFIG): each spoilt one is counted, and every read
    returns, each lost answer asked for again."""
    rig = start_rig()
    with Line(rig.url, corrupt={10, 20, 21, 30}, drop={15, 40, 41}) as line:
        with make_device(line.url, DeviceConfig(watchdog=1.0, timeout_periods=200)) as device:
            first = device.seq
            readings = [device.read() for _ in range(60)]
            asked = device.seq - first
    assert line.corrupted == 4 and line.dropped == 3 and device.bad_crc == 4
    assert len(readings) == 60 and asked >= 60 + 4 + 3  # each answer lost cost one PING more


def test_the_flags_of_a_commands_answer_reach_the_next_reading_once(start_rig):
    """A COMMAND's STATE is read by the next exchange, not waited for: the CRC it reports (a bad
    frame before it) and its LATE (it came 0.3 s after the one before) are in the next reading,
    and in that one only."""
    rig = start_rig()
    with make_device(rig.url, DeviceConfig(watchdog=1.0)) as device:
        bad = bytearray(p.encode_command(900, 0.3))
        bad[-1] ^= 0xFF
        device.port.write(bytes(bad))  # a frame spoilt on the line
        device.write(0.1)  # the first command: not late
        assert device.read().flags & (Flag.CRC | Flag.LATE) == Flag.CRC
        assert not device.read().flags & Flag.CRC
        time.sleep(0.3)
        device.write(0.1)
        assert device.read().flags & (Flag.CRC | Flag.LATE) == Flag.LATE
        reading = device.read()
        assert not reading.flags & Flag.LATE and reading.torque == pytest.approx(0.1)  # not the bad one's 0.3


@pytest.mark.parametrize(
    "url, message",
    [
        ("tcp://127.0.0.1:1", r"no device for 'tcp://127.0.0.1:1'; allowed: serial:///dev/ttyACM0\?baud="
                              r"921600, socket://HOST:PORT or NAME://... of a device plugin \(installed: "),
        ("qube", "no device for 'qube'"),
    ],
)  # fmt: skip
def test_an_unknown_scheme_or_plugin_names_those_allowed(url, message):
    with pytest.raises(ValueError, match=message):
        make_device(url)


def test_transports_that_cannot_open_are_one_clear_error(tmp_path):
    with pytest.raises(RigError, match="cannot open the device serial:///nonexistent/tty"):
        make_device("serial:///nonexistent/tty?baud=115200").open()
    with pytest.raises(ValueError, match=r"a serial device is serial://PATH\[\?baud=N\]"):
        make_device("serial:///dev/ttyACM0?speed=9").open()
    with pytest.raises(ValueError, match="counts_per_rev must be a pair"):
        DeviceConfig(counts_per_rev=1024)


class Wire(threading.Thread):
    """A serial cable to the emulated rig: the master end of a pseudo-terminal joined to a
    socket of the emulator, bytes passed as they come, both ways (socat's job)."""

    def __init__(self, url):
        super().__init__(daemon=True)
        host, _, port = url.removeprefix("socket://").rpartition(":")
        self.sock = socket.create_connection((host, int(port)))
        self.master, slave = os.openpty()
        tty.setraw(slave)  # bytes as they are: no echo, no line discipline
        self.path, self.done = os.ttyname(slave), False
        self.slave = slave

    def run(self):
        while not self.done:
            ready, _, _ = select.select([self.master, self.sock], [], [], 0.05)
            if self.master in ready:
                self.sock.sendall(os.read(self.master, 4096))
            if self.sock in ready:
                os.write(self.master, self.sock.recv(4096))

    def close(self):
        self.done = True
        self.join()
        while select.select([self.master], [], [], 0)[0]:  # what the host wrote last (its torque 0)
            self.sock.sendall(os.read(self.master, 4096))
        for fd in (self.master, self.slave):
            os.close(fd)
        self.sock.close()


def test_a_board_on_a_serial_port(start_rig, stopped_log):
    rig = start_rig()
    wire = Wire(rig.url)
    wire.start()
    try:
        with make_device(f"serial://{wire.path}?baud=921600", DeviceConfig(watchdog=1.0)) as device:
            assert device.read().counts == (0, 0)
            device.write(0.3)
            time.sleep(0.03)
            assert device.read().torque == pytest.approx(0.3)
        time.sleep(0.02)  # close's torque 0 goes down the wire (the log waits for the rig's tick)
    finally:
        wire.close()
    assert_the_host_stopped_it(stopped_log(rig), 0.3)  # close sent torque 0 down the line


PLUGIN = '''
"""A vendor's board as a package of its own: it keeps what it was told, in memory."""
from rip_gym.rig.device import Device, Reading
from rip_gym.rig.protocol import Flag

WRITES = []


class MemoryBoard(Device):
    def __init__(self, url, config):
        super().__init__(config)
        self.url = url

    def _open(self):
        WRITES.append("open")

    def read(self):
        return Reading(0, (0, 0), WRITES[-1] if isinstance(WRITES[-1], float) else 0.0, Flag(0), 0.0)

    def write(self, torque):
        WRITES.append(torque)

    def zero_encoders(self):
        return self.read()

    def _close(self):
        WRITES.append("closed")
'''


def test_a_plugin_device_through_its_entry_point(tmp_path, monkeypatch):
    (tmp_path / "memory_board.py").write_text(textwrap.dedent(PLUGIN))
    info = tmp_path / "memory_board-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: memory-board\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[rip_gym.devices]\nmemory = memory_board:MemoryBoard\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "memory_board" not in sys.modules  # found by its metadata, imported only when named
    with pytest.raises(RuntimeError), make_device("memory://board-1") as device:
        device.write(0.25)
        assert device.read().torque == 0.25 and device.url == "memory://board-1"
        raise RuntimeError("a bug in the loop")
    assert sys.modules["memory_board"].WRITES == ["open", 0.25, 0.0, "closed"]
