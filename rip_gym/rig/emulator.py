"""Layer 3: an emulated rig: the simulated plant behind the rig protocol, on a socket, in wall-clock time.

It does what a board does, and its loop is the reference of a firmware's loop:

    every tick of the device's clock (the plant's dt: 1 ms unless --env dt= says otherwise):
        sample the encoders (the counts the STATEs report until the next tick)
        torque = the last COMMAND, saturated at the torque limit (the device's or CONFIG's, the lower)
        if no COMMAND came for watchdog_us: torque = 0, flag WATCHDOG (until the next COMMAND)
        if |arm angle| > arm_limit: flag LIMIT, and a torque that drives the arm further out is 0
        apply the torque until the next tick; log the tick
    on every frame received (a UART interrupt's work):
        a bad CRC: drop it, flag CRC; else act on it (COMMAND: note it and its time, and
        flag LATE if it came more than 1.5 periods after the one before; CONFIG; ZERO: the
        counts become 0 here; PING: nothing) and answer one STATE: the frame's sequence
        number echoed, the last sample's time and counts, the applied torque, the flags

What a link and a board add, each seeded: a latency (every frame takes effect a fixed time
plus a uniform jitter after it arrived, in order), a rate of frames lost (no effect, no
answer) and of STATEs corrupted (one bit flipped: the host counts a bad CRC). Which frames
are lost or corrupted and by how much each is delayed depend on the seed and the frames'
order alone, not on how they were batched on the way.

One host at a time: a second connection is refused with a line of text saying so (the first
keeps control), and a connection that sends `GARBAGE_LIMIT` bytes in a row that make
no frame is dropped with a line saying why; the emulator then serves the next one. It
listens on loopback unless told another address. A disconnected host leaves the torque as
it was, as a serial cable does: the watchdog is what stops it.

A reality profile (``reality=NAME``, [`rip_gym.rig.reality`][]) gives the plant what the
env's model lacks (parameters off, a cable, breakaway friction, a voltage-driven motor) and
the link its latency and jitter, on top of the settings' own; the host is told none of it.

The log (``log=PATH``, CSV, written atomically when the emulator starts, its header only, so that
a place it cannot write is refused then, and when it stops): with a profile, a first line
``# reality: JSON`` of its values ([`log_header`][rip_gym.rig.emulator.log_header]); then one
row a tick, with the device's clock: ``t`` (s), ``torque`` (applied, N·m: the device's
saturated command), ``command`` (the last one received), ``counts1``, ``counts2``, the true
``theta1``, ``theta2`` (rad), ``flags``, ``lateness`` (s, how late the tick ran) and
``arm_torque`` (N·m, all the plant's arm got over the tick: ``torque`` but for a profile's
motor, cable and breakaway friction).

[`start_emulator`][rip_gym.rig.emulator.start_emulator] runs one in a subprocess and returns its address and a handle to stop it.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from rip_gym.checks import real
from rip_gym.files import atomic_open
from rip_gym.model.actuator import TORQUE_LIMIT
from rip_gym.model.params import get_params
from rip_gym.rig import protocol as p
from rip_gym.rig.reality import Reality, get_reality
from rip_gym.sim.sensors import encoder_count
from rip_gym.sim.simulator import (
    W_DTHETA1,
    W_READING1,
    W_READING2,
    W_THETA1,
    W_THETA2,
    Simulator,
    check_settings,
)

__all__ = [
    "GARBAGE_LIMIT",
    "LOG_COLUMNS",
    "Emulator",
    "EmulatorSettings",
    "RunningEmulator",
    "log_header",
    "read_log",
    "serve",
    "start_emulator",
]

#: Bytes in a row that make no frame after which a connection is dropped.
GARBAGE_LIMIT = 256
LOG_COLUMNS = ("t", "torque", "command", "counts1", "counts2", "theta1", "theta2", "flags", "lateness", "arm_torque")
#: The log's first line, with a reality profile: this, then the profile's values as JSON.
REALITY_LINE = "# reality: "
#: The plant's torque limit (N·m) under a profile that adds torques: the device's limit
#: saturates the command; the cable's and the friction's torques are not the motor's.
PLANT_LIMIT = 100.0
#: The plant's settings the emulator changes from the env's: a board samples faster than the host.
PLANT_DEFAULTS = {"dt": 0.001, "substeps": 1}
#: Seconds a refused connection is kept for its peer to read why, once told.
LINGER = 5.0
#: Seconds a refused connection waits for its peer's first bytes before it is told nothing and
#: closed (a host compiling its kernels on a loaded machine took over 5 s between connecting
#: and its first frame).
QUIET_LIMIT = 60.0
#: A COMMAND this many periods after the one before is late.
LATE_PERIODS = 1.5
REFUSED_BUSY = b"rip-gym emulator: refused: another host controls this rig\n"


@dataclasses.dataclass(frozen=True)
class EmulatorSettings:
    """What an emulated rig is (see the module's docstring).

    Attributes
    ----------
    listen : str
        ``socket://HOST:PORT``; port 0 takes a free one.
    env : mapping
        The plant's keywords, those of [`rip_gym.sim.simulator.Simulator`][]; ``dt`` is
        the tick (default `PLANT_DEFAULTS`), ``torque_limit`` the device's own,
        ``arm_limit`` (rad) its limit, ``encoder_counts`` (integers) its encoders.
    seed : int
        Seeds the plant's noise and the link's jitter, losses and corruptions.
    latency, jitter : float
        Seconds between a frame's arrival and its effect: latency + U(0, jitter).
    drop, corrupt : float
        Rates in [0, 1) of frames lost and of STATEs sent with a bit flipped.
    watchdog_ms : float
        The watchdog's time until a CONFIG sets another.
    log : str or None
        The CSV to write when the emulator stops.
    version : int
        The protocol version it speaks (another than `rip_gym.rig.protocol.VERSION`
        emulates an old firmware, for tests).
    reality : str or None
        A profile of [`rip_gym.rig.reality.PROFILES`][] (None: the env's model itself).
    """

    listen: str = "socket://127.0.0.1:0"
    env: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    seed: int = 0
    latency: float = 0.0
    jitter: float = 0.0
    drop: float = 0.0
    corrupt: float = 0.0
    watchdog_ms: float = 50.0
    log: str | None = None
    version: int = p.VERSION
    reality: str | None = None

    def __post_init__(self) -> None:
        listen_address(self.listen)
        if self.reality is not None and not isinstance(self.reality, str):
            raise ValueError(f"reality must be None or a profile's name, got {self.reality!r}")
        get_reality(self.reality)
        real("seed", self.seed, 0, integer=True)
        for name in ("latency", "jitter", "watchdog_ms"):
            real(name, getattr(self, name), 0.0)
        for name in ("drop", "corrupt"):
            if real(name, getattr(self, name), 0.0) >= 1.0:
                value = getattr(self, name)
                raise ValueError(f"{name} is a rate of frames and must be in [0, 1), got {value!r}")
        if not isinstance(self.env, Mapping):
            raise ValueError(f"env must be a mapping of the plant's keywords, got {self.env!r}")


def listen_address(url: str) -> tuple[str, int]:
    """(host, port) of a ``socket://HOST:PORT`` to listen on, or a ValueError saying what is allowed."""
    parts = urllib.parse.urlsplit(url) if isinstance(url, str) else None
    try:
        port = parts.port if parts is not None else None
    except ValueError:  # a port that is not a number or beyond 65535
        port = None
    if parts is None or parts.scheme != "socket" or not parts.hostname or port is None:
        raise ValueError(f"the emulator listens on socket://HOST:PORT (port 0: a free one), got {url!r}")
    return parts.hostname, port


def plant(env: Mapping[str, Any], reality: Reality | None = None) -> Simulator:
    """The emulated plant of the env's keywords `env` (`PLANT_DEFAULTS` beneath them), its
    parameters those of `reality` if given, its torque limit `PLANT_LIMIT` if the profile adds torques.

    Raises
    ------
    ValueError
        For a keyword the simulator does not take or refuses, or an ideal encoder (None
        counts): a board reports integers.
    """
    check_settings(env)
    settings = {**PLANT_DEFAULTS, **env}
    if reality is not None:
        settings["params"] = reality.plant_params(get_params(env.get("params"))).as_dict()
        if reality.torques:
            settings["torque_limit"] = PLANT_LIMIT
    sim = Simulator(1, **settings)
    if 0 in sim.encoder_counts:
        raise ValueError("the emulated rig reports integer counts: encoder_counts must be integers, not None")
    return sim


class Emulator:
    """The board: the plant, its encoders, the firmware's state; [`tick`][rip_gym.rig.emulator.Emulator.tick] and [`answer`][rip_gym.rig.emulator.Emulator.answer]
    are the two halves of the loop of the module's docstring."""

    def __init__(self, settings: EmulatorSettings) -> None:
        self.settings = settings
        self.reality = get_reality(settings.reality)
        self.sim = plant(settings.env, self.reality)
        self.rng = np.random.default_rng(settings.seed)
        self.sim.reset_rig(0, self.rng, (0.0, -math.pi / 2, 0.0, 0.0))  # hanging at rest
        # The first step loads the compiled kernel (tens of ms): a copy takes it before the clock starts.
        copy.deepcopy(self.sim).step(np.zeros(1), [np.random.default_rng(0)])
        self.t0 = time.perf_counter()
        self.offset = self._raw_counts()  # counts start at 0 where the joints are
        self.sample = (0, (0, 0))  # device µs and counts of the last tick
        self.command, self.last_command, self.torque = 0.0, -math.inf, 0.0
        self.watchdog, self.period = settings.watchdog_ms * 1e-3, 0.0
        #: The device's own limit: the env's, which a profile's plant may not share.
        self.device_limit = float(settings.env.get("torque_limit", TORQUE_LIMIT))
        self.limit = self.device_limit
        self.current = 0.0  # a profile's motor's (A)
        self.latched = p.Flag(0)  # WATCHDOG and LIMIT: what holds now
        self.events = p.Flag(0)  # LATE, CRC and REFUSED: since the last STATE
        self.sent = 0
        self.rows: list[tuple[float, ...]] = []
        try:  # its header now: a log that cannot be written is refused here, not lost at the stop
            self.write_log()
        except OSError as err:
            raise OSError(err.errno, f"cannot write the log {settings.log}: {err.strerror}") from None

    def now(self) -> float:
        """The device's clock (s since it started)."""
        return time.perf_counter() - self.t0

    def _raw_counts(self) -> np.ndarray:
        w = self.sim.W[0]
        return np.array([encoder_count(w[W_READING1], self.sim.encoder_counts[0]),
                         encoder_count(w[W_READING2], self.sim.encoder_counts[1])])  # fmt: skip

    def tick(self, t: float, lateness: float) -> None:
        """One tick of the device's loop at its clock's `t` (s)."""
        w = self.sim.W[0]
        counts = self._raw_counts() - self.offset
        self.sample = (int(t * 1e6), (int(counts[0]), int(counts[1])))
        if t - self.last_command > self.watchdog:
            self.latched |= p.Flag.WATCHDOG
        torque = 0.0 if self.latched & p.Flag.WATCHDOG else min(max(self.command, -self.limit), self.limit)
        self.latched &= ~p.Flag.LIMIT
        arm_limit, theta1 = self.sim.arm_limit, w[W_THETA1]
        if arm_limit is not None and abs(theta1) > arm_limit:
            self.latched |= p.Flag.LIMIT
            # only a torque back towards the limit passes: the arm must not be stuck beyond it
            torque = torque if torque * theta1 < 0.0 else 0.0
        self.torque = torque
        arm = self._arm_torque(torque, w[W_THETA1], w[W_DTHETA1])
        self.rows.append((t, self.torque, self.command, *self.sample[1], w[W_THETA1], w[W_THETA2],
                          int(self.latched), lateness, arm))  # fmt: skip
        self.sim.step(np.array([arm / self.sim.torque_limit]), [self.rng])

    def _arm_torque(self, torque: float, theta1: float, speed: float) -> float:
        """What the arm gets over a tick from the device's `torque`: itself without a profile's torques."""
        reality = self.reality
        if reality is None or not reality.torques:
            return torque
        if reality.motor is not None:
            self.current = reality.motor.current(self.current, torque, speed, self.sim.dt)
            torque = reality.motor.torque_constant * self.current
        return reality.arm_torque(torque, theta1, speed)

    def answer(self, frame: p.Frame, t: float) -> bytes:
        """Act on a frame received at the clock's `t` (s); the STATE that answers it."""
        if frame.version == self.settings.version:
            self._act(frame, t)
        flags = self.latched | self.events
        self.events = p.Flag(0)
        state = p.State(frame.seq, self.sample[0], self.sample[1], self.torque, flags)
        self.sent += 1
        return p.encode_state(self.sent, state, self.settings.version)

    def _act(self, frame: p.Frame, t: float) -> None:
        try:
            if frame.kind == p.Message.COMMAND:
                self._command(p.decode_command(frame), t)
            elif frame.kind == p.Message.CONFIG:
                self._configure(p.decode_config(frame))
            elif frame.kind == p.Message.ZERO:
                self.offset = self._raw_counts()
                self.sample = (self.sample[0], (0, 0))
        except p.ProtocolError:  # a frame of a known type with another payload: answered, not acted on
            self.events |= p.Flag.REFUSED

    def _command(self, torque: float, t: float) -> None:
        since = t - self.last_command  # inf before the first
        if self.period and math.isfinite(since) and since > LATE_PERIODS * self.period:
            self.events |= p.Flag.LATE
        self.command = torque if math.isfinite(torque) else 0.0
        self.last_command = t
        self.latched &= ~p.Flag.WATCHDOG

    def _configure(self, config: p.Config) -> None:
        if tuple(config.counts_per_rev) != self.sim.encoder_counts:
            self.events |= p.Flag.REFUSED
            return
        self.period, self.watchdog = config.period_us * 1e-6, config.watchdog_us * 1e-6
        self.limit = min(self.device_limit, abs(config.torque_limit))

    def write_log(self) -> None:
        """Write the log of every tick (if the settings name one), atomically."""
        if self.settings.log is None:
            return
        header = [] if self.reality is None else [REALITY_LINE + json.dumps(self.reality.header())]
        lines = [*header, ",".join(LOG_COLUMNS)] + [",".join(f"{v:.9g}" for v in row) for row in self.rows]
        with atomic_open(self.settings.log) as fh:
            fh.write(("\n".join(lines) + "\n").encode())


class _Link:
    """The socket side: one controlling connection, frames delayed by the latency, lost or corrupted."""

    def __init__(self, emulator: Emulator, listener: socket.socket) -> None:
        self.emulator, self.listener, self.settings = emulator, listener, emulator.settings
        # a stream for each kind of draw, apart from the plant's: what befalls the n-th frame depends on
        # the seed alone, not on how the frames were batched on arrival (one stream's draws interleave)
        self.delays, self.losses, self.corruptions = (np.random.default_rng([emulator.settings.seed, 1, k])
                                                      for k in range(3))  # fmt: skip
        reality = emulator.reality
        self.latency = self.settings.latency + (0.0 if reality is None else reality.latency)
        self.jitter = self.settings.jitter + (0.0 if reality is None else reality.jitter)
        self.conn: socket.socket | None = None
        self.parser = p.Parser()
        self.pending: deque[tuple[float, p.Frame]] = deque()  # (when due, frame), in order
        # refused connections: when they are closed, and why (sent once they send: a host that
        # opens a serial port throws away what came before)
        self.closing: dict[socket.socket, tuple[float, bytes]] = {}

    def sockets(self) -> list[socket.socket]:
        return [self.listener, *self.closing] + ([self.conn] if self.conn is not None else [])

    def accept(self, t: float) -> None:
        conn, _ = self.listener.accept()
        if self.conn is not None:
            self.refuse(conn, REFUSED_BUSY, t)
            return
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # a frame goes out at once
        self.conn, self.parser = conn, p.Parser()

    def receive(self, t: float) -> None:
        """Read what the host sent; its frames are due latency + jitter after `t`."""
        try:
            data = self.conn.recv(4096)
        except OSError:
            data = b""
        if not data:
            self.drop_connection()
            return
        crc_before = self.parser.bad_crc
        for frame in self.parser.feed(data):
            due = t + self.latency + self.delays.uniform(0.0, self.jitter)
            self.pending.append((max(due, self.pending[-1][0]) if self.pending else due, frame))
        if self.parser.bad_crc > crc_before:
            self.emulator.events |= p.Flag.CRC
        if self.parser.run > GARBAGE_LIMIT:
            why = f"rip-gym emulator: dropped: {self.parser.run} bytes that make no frame\n"
            self.refuse(self.conn, why.encode(), t, at_once=True)
            self.conn = None
            self.pending.clear()

    def refuse(self, conn: socket.socket, message: bytes, t: float, at_once: bool = False) -> None:
        """Serve a connection no more: it is told why at once or when it next sends (within
        QUIET_LIMIT s), and closed when its peer hangs up or LINGER s after it was told (closed
        with unread bytes in it, it would be reset, and the peer's system would throw the
        message away)."""
        self.closing[conn] = (t + QUIET_LIMIT, message)
        if at_once:
            self._tell(conn, t)

    def _tell(self, conn: socket.socket, t: float) -> None:
        message = self.closing[conn][1]
        if message:
            conn.sendall(message)
            conn.shutdown(socket.SHUT_WR)
            self.closing[conn] = (t + LINGER, b"")

    def linger(self, readable: list[socket.socket], t: float) -> None:
        """Answer what refused connections send with why; close those done or out of time."""
        for conn, (until, _) in list(self.closing.items()):
            try:
                data = conn.recv(4096) if conn in readable else None
                if data:  # only then: told before its peer sends, a host opening its port throws it away
                    self._tell(conn, t)
                done = t >= until or data == b""
            except OSError:
                done = True
            if done:
                conn.close()
                del self.closing[conn]

    def drop_connection(self) -> None:
        """The host hung up: what it sent before still takes effect when due (a line's latency
        delivers it all the same), unanswered."""
        if self.conn is not None:
            self.conn.close()
        self.conn = None

    def close(self) -> None:
        """Close every connection (the emulator stops)."""
        self.drop_connection()
        for conn in self.closing:
            conn.close()

    def next_due(self) -> float:
        return self.pending[0][0] if self.pending else math.inf

    def serve_due(self, t: float) -> None:
        """Act on the frames due by `t` and send their STATEs (some lost, some corrupted) to the
        host, if it is still there."""
        while self.pending and self.pending[0][0] <= t:
            _, frame = self.pending.popleft()
            if self.losses.uniform() < self.settings.drop:
                continue
            reply = bytearray(self.emulator.answer(frame, t))
            if self.corruptions.uniform() < self.settings.corrupt:
                reply[self.corruptions.integers(2, len(reply))] ^= 1 << int(self.corruptions.integers(8))
            if self.conn is None:
                continue
            try:
                self.conn.sendall(reply)
            except OSError:
                self.drop_connection()


#: How far behind its clock the loop may fall before it gives up catching up (s).
MAX_BEHIND = 0.1


def serve(settings: EmulatorSettings, ready: Any = None) -> int:
    """Run an emulated rig until SIGTERM or SIGINT; write its log; returns the exit code 0.

    Parameters
    ----------
    settings : EmulatorSettings
        What it emulates and where it listens.
    ready : callable or None
        Called with the address it listens on (``socket://HOST:PORT``) and its clock's origin
        (``time.perf_counter()`` at its 0) once it listens; None prints them.

    Raises
    ------
    ValueError
        For bad settings (the plant's keywords included).
    OSError
        If it cannot listen there (the message names the address: a port taken, ...).
    """
    emulator = Emulator(settings)
    listener = _listen(settings.listen)
    stop = _stop_on_signals()
    host, port = listener.getsockname()[:2]
    (ready or _announce)(f"socket://{host}:{port}", emulator.t0)
    link, tick = _Link(emulator, listener), emulator.sim.dt
    next_tick = emulator.now()
    try:
        while not stop:
            timeout = max(0.0, min(next_tick, link.next_due()) - emulator.now())
            readable, _, _ = select.select(link.sockets(), [], [], timeout)
            t = emulator.now()
            link.linger(readable, t)  # first: receive() may refuse a connection whose bytes it took
            if listener in readable:
                link.accept(t)
            if link.conn is not None and link.conn in readable:
                link.receive(t)
            link.serve_due(t)
            if t - next_tick > MAX_BEHIND:  # stalled (a suspended process): the plant resumes from now
                next_tick = t
            while next_tick <= t:
                emulator.tick(next_tick, t - next_tick)
                next_tick += tick
    finally:
        link.close()
        listener.close()
        emulator.write_log()
    return 0


def _announce(url: str, origin: float) -> None:
    print(f"listening on {url} clock {origin!r}", flush=True)


def _listen(url: str) -> socket.socket:
    host, port = listen_address(url)
    listener = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        listener.bind((host, port))
    except OSError as err:
        listener.close()
        why = "the port is taken" if err.errno == 98 else err.strerror
        raise OSError(err.errno, f"cannot listen on {url}: {why}") from None
    listener.listen(2)
    return listener


def _stop_on_signals() -> list[int]:
    """A list that SIGTERM and SIGINT put their number in: the loop stops when it is not empty."""
    stop: list[int] = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda number, frame: stop.append(number))
    return stop


class RunningEmulator:
    """An emulator in a subprocess: its address, and [`stop`][rip_gym.rig.emulator.RunningEmulator.stop] (also on leaving a ``with``).

    Attributes
    ----------
    url : str
        ``socket://HOST:PORT``, for ``RigEnv(device=...)``.
    origin : float
        ``time.perf_counter()`` at 0 of its clock (its log's ``t``): the same clock in every
        process of a machine whose perf_counter is the system's monotonic clock (Linux).
    process : subprocess.Popen
        The subprocess.
    log : str or None
        Its log's path (written when it stops; [`read_log`][rip_gym.rig.emulator.read_log]).
    """

    def __init__(self, url: str, origin: float, process: subprocess.Popen, log: str | None) -> None:
        self.url, self.origin, self.process, self.log = url, origin, process, log

    def stop(self, timeout: float = 10.0) -> int:
        """Stop it (SIGTERM: it writes its log), killing it if it does not stop in `timeout` s."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        for stream in (self.process.stdout, self.process.stderr):
            if stream is not None:
                stream.close()
        return self.process.returncode

    def __enter__(self) -> RunningEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_emulator(
    settings: EmulatorSettings | None = None, timeout: float = 600.0, **kwargs: Any
) -> RunningEmulator:
    """Start an emulated rig in a subprocess; returns once it listens.

    Parameters
    ----------
    settings : EmulatorSettings or None
        What to emulate; None: ``EmulatorSettings(**kwargs)``.
    timeout : float
        Seconds to wait for it to listen: its first start compiles the plant, which took
        4 min 48 s on two cores at load 6-7. An emulator that dies is reported at once.

    Raises
    ------
    ValueError
        For bad settings, before anything starts.
    RigError
        If it does not start (the message has its error).
    """
    settings = settings if settings is not None else EmulatorSettings(**kwargs)
    plant(settings.env, get_reality(settings.reality))  # its refusal here, not in the subprocess
    config = json.dumps({**dataclasses.asdict(settings), "env": dict(settings.env)})
    process = subprocess.Popen(
        [sys.executable, "-m", "rip_gym.rig.emulator", config],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    ready, _, _ = select.select([process.stdout], [], [], timeout)
    line = process.stdout.readline() if ready else ""
    if not line.startswith("listening on "):
        if process.poll() is None:
            process.kill()
        error = process.communicate()[1].strip().splitlines()
        raise p.RigError(f"the emulator did not start: {error[-1] if error else line.strip() or 'no answer'}")
    url, _, origin = line.removeprefix("listening on ").partition(" clock ")
    return RunningEmulator(url, float(origin), process, settings.log)


def read_log(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """An emulator's log: its columns (`LOG_COLUMNS`) by name, one entry a tick."""
    data = np.loadtxt(path, delimiter=",", comments="#", skiprows=1 + bool(log_header(path)), ndmin=2)
    return {name: data[:, j] for j, name in enumerate(LOG_COLUMNS)}


def log_header(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The reality profile's values in an emulator's log ({} for a log of the model itself):
    the truth an experiment may score against, which the host never saw."""
    with open(path, encoding="utf-8") as fh:
        first = fh.readline()
    return json.loads(first.removeprefix(REALITY_LINE)) if first.startswith(REALITY_LINE) else {}


def _main(argv: Sequence[str]) -> int:
    """``python -m rip_gym.rig.emulator SETTINGS_JSON``: what [`start_emulator`][rip_gym.rig.emulator.start_emulator] runs."""
    try:
        return serve(EmulatorSettings(**json.loads(argv[0])))
    except (ValueError, OSError) as err:
        print(f"rip-gym emulator: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    code = _main(sys.argv[1:])
    # Its log is written: the interpreter's teardown (numba's and LLVM's, half a second) would
    # only keep whoever stops it waiting.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
