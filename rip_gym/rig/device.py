"""Layer 3: the host's side of a rig: the Device interface, the protocol's device by URL, device plugins.

A [`Device`][rip_gym.rig.device.Device] is what a control loop drives: ``open()``, ``read()`` (a [`Reading`][rip_gym.rig.device.Reading]),
``write(torque)`` in N·m, ``zero_encoders()``, ``close()``, and a context manager. Torque 0
is sent on ``close()`` (so on leaving a ``with``, an exception included) and on SIGINT and
SIGTERM while the device is open, before the signal does what it did before (SIGINT's
``KeyboardInterrupt``; SIGTERM's exit, as ``SystemExit(143)`` so that ``finally`` runs).

[`make_device`][rip_gym.rig.device.make_device] picks the device by the URL's scheme:

- ``serial:///dev/ttyACM0?baud=921600``: a board on a serial port, speaking
  [`rip_gym.rig.protocol`][];
- ``socket://HOST:PORT``: the same over TCP (the emulator, or a board on the network);
- ``NAME://...`` or ``NAME``: the device plugin ``NAME``, an entry point of the group
  ``rip_gym.devices`` in a package's metadata, loaded only when named:

      [project.entry-points."rip_gym.devices"]
      qube = "my_qube.device:QubeDevice"   # (url, config) -> Device

Transports come from pyserial's ``serial_for_url`` (the ``rig`` extra). A device that stops
answering for `DeviceConfig.timeout_periods` periods gets torque 0 and raises
[`RigError`][rip_gym.rig.protocol.RigError]; a lost answer is asked for again once a period.
"""

from __future__ import annotations

import abc
import dataclasses
import importlib.metadata
import math
import signal
import socket
import threading
import time
import urllib.parse
from typing import Any

from rip_gym.checks import real
from rip_gym.extras import missing_extra
from rip_gym.model.actuator import TORQUE_LIMIT
from rip_gym.rig import protocol as p
from rip_gym.rig.protocol import Flag, RigError

__all__ = [
    "ENTRY_POINT_GROUP",
    "SCHEMES",
    "Device",
    "DeviceConfig",
    "ProtocolDevice",
    "Reading",
    "device_plugins",
    "make_device",
    "open_transport",
]

#: The entry-point group in which packages declare their devices.
ENTRY_POINT_GROUP = "rip_gym.devices"
#: The built-in schemes and an example of each, for the messages.
SCHEMES = {"serial": "serial:///dev/ttyACM0?baud=921600", "socket": "socket://HOST:PORT"}
#: How long a board may take to answer its first PING (one that resets when its port opens).
OPEN_TIMEOUT = 2.0
STATE_SIZE = p.HEADER.size + 19 + p.CRC.size


@dataclasses.dataclass(frozen=True)
class DeviceConfig:
    """What the host tells the device (the CONFIG frame) and how long it waits for it.

    Attributes
    ----------
    period : float
        The host's control period (s).
    watchdog : float
        The device's watchdog (s): torque 0 after this long without a command.
    torque_limit : float
        N·m; the device saturates at this or its own limit, the lower.
    counts_per_rev : (int, int)
        Encoder counts per revolution of the arm and the pendulum; a device whose
        encoders differ refuses the configuration.
    timeout_periods : int
        Periods without an answer after which the device is silent: 10, the watchdog's 50 ms
        at 5 ms (a loaded machine stalls a process for 20 ms now and then).
    """

    period: float = 0.005
    watchdog: float = 0.05
    torque_limit: float = TORQUE_LIMIT
    counts_per_rev: tuple[int, int] = (1024, 1024)
    timeout_periods: int = 10

    def __post_init__(self) -> None:
        for name in ("period", "watchdog", "torque_limit"):
            real(name, getattr(self, name), 0.0, strict=True)
        counts = self.counts_per_rev
        if not (isinstance(counts, (tuple, list)) and len(counts) == 2):
            raise ValueError(f"counts_per_rev must be a pair (arm, pendulum) of integers > 0, got {counts!r}")
        for n in counts:
            real("counts_per_rev", n, 0, strict=True, integer=True)
        real("timeout_periods", self.timeout_periods, 1, integer=True)

    def frame(self) -> p.Config:
        """The CONFIG payload."""
        us = round(self.period * 1e6), round(self.watchdog * 1e6)
        return p.Config(*us, self.torque_limit, tuple(self.counts_per_rev))


@dataclasses.dataclass(frozen=True)
class Reading:
    """What a device read: its clock, the encoder counts, the torque it applied and its flags.

    Attributes
    ----------
    device_us : int
        The device's clock when it sampled the counts (µs, wrapping at 2³²).
    counts : (int, int)
        Arm and pendulum counts since the last zeroing.
    torque : float
        The torque it applied (N·m).
    flags : Flag
        Its flags, of every answer since the previous reading.
    round_trip : float
        Seconds from the request sent to its answer received.
    """

    device_us: int
    counts: tuple[int, int]
    torque: float
    flags: Flag
    round_trip: float


class Device(abc.ABC):
    """The interface of a rig; subclasses implement `_open`, [`read`][rip_gym.rig.device.Device.read], [`write`][rip_gym.rig.device.Device.write],
    [`zero_encoders`][rip_gym.rig.device.Device.zero_encoders] and `_close`, and get torque 0 on close and on signals."""

    config: DeviceConfig

    def __init__(self, config: DeviceConfig) -> None:
        self.config = config
        self._previous: dict[int, Any] = {}

    def open(self) -> None:
        """Connect, check and configure the device; from here on SIGINT and SIGTERM send torque 0."""
        self._open()
        if threading.current_thread() is threading.main_thread():  # signals reach the main thread only
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.stop()
        previous = self._previous.get(signum)
        if callable(previous):  # SIGINT's default raises KeyboardInterrupt
            previous(signum, frame)
        elif previous != signal.SIG_IGN:
            raise SystemExit(128 + signum)

    def stop(self) -> None:
        """Send torque 0, whatever state the link is in (a broken one raises nothing here)."""
        try:
            self.write(0.0)
        except (OSError, ValueError):
            pass

    def close(self) -> None:
        """Send torque 0, give the signals back their handlers, disconnect."""
        try:
            self.stop()
        finally:
            for sig, previous in self._previous.items():
                signal.signal(sig, previous)
            self._previous.clear()
            self._close()

    def __enter__(self) -> Device:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @abc.abstractmethod
    def _open(self) -> None:
        """Connect and configure."""

    @abc.abstractmethod
    def read(self) -> Reading:
        """A reading taken now (raises RigError if the device is silent)."""

    @abc.abstractmethod
    def write(self, torque: float) -> None:
        """Command `torque` (N·m), without waiting."""

    @abc.abstractmethod
    def zero_encoders(self) -> Reading:
        """Make the counts 0 where the joints are; the reading after it."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Disconnect."""


def _serial() -> Any:
    try:
        import serial
    except ImportError:
        raise missing_extra("a rig needs pyserial", "rig") from None
    return serial


def open_transport(url: str) -> Any:
    """A pyserial port for a ``serial://`` or ``socket://`` URL, open.

    Raises
    ------
    ValueError
        For another scheme or an unknown option (the message names those allowed).
    RigError
        If it cannot be opened.
    """
    serial = _serial()
    parts = urllib.parse.urlsplit(url)
    options = urllib.parse.parse_qs(parts.query)
    try:
        if parts.scheme == "serial":
            unknown = sorted(set(options) - {"baud"})
            if unknown or not parts.path:
                example = SCHEMES["serial"]
                raise ValueError(f"a serial device is serial://PATH[?baud=N], e.g. {example}; got {url!r}")
            baud = int(real("baud", int(options.get("baud", ["921600"])[0]), 1, integer=True))
            port = serial.serial_for_url(parts.path, baudrate=baud, timeout=0)
        else:
            port = serial.serial_for_url(url, timeout=0)
            port._socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # small frames go out at once
    except serial.SerialException as err:
        raise RigError(f"cannot open the device {url}: {err}") from None
    return port


class ProtocolDevice(Device):
    """A board (or the emulator) speaking [`rip_gym.rig.protocol`][] over a pyserial transport.

    Attributes
    ----------
    bad_crc : int
        Frames from the device dropped for their CRC.
    """

    def __init__(self, url: str, config: DeviceConfig) -> None:
        super().__init__(config)
        self.url, self.port, self.parser, self.seq = url, None, p.Parser(), 0
        self._flags = Flag(0)
        self._heard = bytearray()  # the first bytes received, to show what a refusing peer said
        self._opened = False

    @property
    def bad_crc(self) -> int:
        return self.parser.bad_crc

    def _open(self) -> None:
        self.port = open_transport(self.url)
        try:
            self._exchange(p.Message.PING, b"", OPEN_TIMEOUT)
            self._opened = True
            reading = self._exchange(p.Message.CONFIG, p.config_payload(self.config.frame()))
        except RigError as err:
            said = self._heard.decode("ascii", "replace").strip()
            self._give_up()
            raise RigError(f"{err}; it said: {said!r}" if said and said.isprintable() else str(err)) from None
        if reading.flags & Flag.REFUSED:
            self._give_up()
            raise RigError(f"the device at {self.url} refused the configuration {self.config.frame()}: "
                           "are the encoder counts per revolution the rig's?")  # fmt: skip

    def _give_up(self) -> None:
        """Torque 0 to whatever holds the port (it may be a rig that failed a check), then close it."""
        self.stop()
        self._close()

    def _send(self, kind: int, payload: bytes) -> int:
        if self.port is None:
            raise RigError(f"the device at {self.url} is not open: open() it first")
        self.seq = (self.seq + 1) & 0xFFFF
        try:
            self.port.write(p.encode(kind, self.seq, payload))
        except (_serial().SerialException, OSError) as err:
            raise RigError(f"cannot write to the device at {self.url}: {err}") from None
        return self.seq

    def write(self, torque: float) -> None:
        if not math.isfinite(torque):
            raise ValueError(f"torque must be finite (N·m), got {torque!r}")
        self._send(p.Message.COMMAND, p.command_payload(torque))

    def read(self) -> Reading:
        return self._exchange(p.Message.PING)

    def zero_encoders(self) -> Reading:
        return self._exchange(p.Message.ZERO)

    def _exchange(self, kind: int, payload: bytes = b"", timeout: float | None = None) -> Reading:
        """Send a frame and wait for its answer, asking again each period; silence: torque 0 and RigError."""
        c = self.config
        timeout = c.timeout_periods * c.period if timeout is None else timeout
        start = time.perf_counter()
        deadline, asked = start + timeout, set()
        while (now := time.perf_counter()) < deadline:
            asked.add(self._send(kind, payload))
            state = self._answer(asked, min(now + c.period, deadline))
            if state is not None:
                flags, self._flags = self._flags | state.flags, Flag(0)
                return Reading(state.device_us, state.counts, state.torque, flags, time.perf_counter() - now)
        self.stop()
        raise RigError(f"the device at {self.url} did not answer for {timeout * 1e3:.0f} ms: torque 0 sent; "
                       "check that it is on and connected")  # fmt: skip

    def _answer(self, asked: set[int], until: float) -> p.State | None:
        """The first STATE answering one of the `asked` frames before `until`, or None; the flags
        of the others are kept for the next reading."""
        serial = _serial()
        while (left := until - time.perf_counter()) > 0:
            self.port.timeout = left
            try:
                # a byte at a time until the device first answers: pyserial throws away what a read
                # got when the peer hangs up in it, and a refusing peer's text should be kept whole
                data = self.port.read(STATE_SIZE if self._opened else 1)
            except serial.SerialException as err:
                raise RigError(f"the device at {self.url} is gone: {err}") from None
            if len(self._heard) < 200:
                self._heard += data[: 200 - len(self._heard)]
            for frame in self.parser.feed(data):
                state = p.decode_state(frame)
                if state.echo in asked:
                    return state
                self._flags |= state.flags
        return None

    def _close(self) -> None:
        if self.port is not None:
            self.port.close()
            self.port = None


def device_plugins() -> dict[str, importlib.metadata.EntryPoint]:
    """The installed device plugins by name (none is imported here)."""
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def make_device(url: str, config: DeviceConfig | None = None) -> Device:
    """The device of `url` (see the module's docstring), not yet open.

    Raises
    ------
    ValueError
        For a scheme that is neither built in nor a plugin's (the message names those allowed).
    """
    config = DeviceConfig() if config is None else config
    scheme = urllib.parse.urlsplit(url).scheme if isinstance(url, str) and "://" in url else url
    if scheme in SCHEMES:
        return ProtocolDevice(url, config)
    plugins = device_plugins()
    if isinstance(scheme, str) and scheme in plugins:
        return plugins[scheme].load()(url, config)
    installed = ", ".join(sorted(plugins)) or "none"
    raise ValueError(
        f"no device for {url!r}; allowed: {', '.join(SCHEMES.values())} or NAME://... of a device plugin "
        f"(installed: {installed}; entry points of the group {ENTRY_POINT_GROUP!r})"
    )
