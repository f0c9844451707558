"""The timed emulated USB-DUX in a process of its own, behind a pyusb backend.

A real USB-DUX runs its firmware on its own 8051 and the host controller moves the bytes; none
of that is Python on the host. The in-process emulator (firmware_io.usbdux.emulator) is, and
its threads share the interpreter lock with the driver's, so a measurement of what the driver
costs the control thread also counts the emulator. :class:`EmulatorProcess` runs the same
emulator, bus clock included, in a child process; :class:`RemoteBackend` is the pyusb backend
the driver uses in the host process. Each host thread gets its own connection (the driver's
AD and PWM threads block in the child at once, as they block in libusb on a real bus), and
while a call waits the calling thread holds no lock, as it would in libusb.

The child builds its board with a factory named ``"module:function"`` (it starts by spawn, so
nothing unpicklable crosses). :func:`time_code_board` is one: its accelerometer channel reads
the time at which the scan was converted, so the host can measure how old a sample is end to
end (:func:`time_code_age_ns`; both processes read the same ``CLOCK_MONOTONIC``).
"""

from __future__ import annotations

import array
import contextlib
import importlib
import multiprocessing
import os
import secrets
import tempfile
import threading
from multiprocessing.connection import Client, Connection, Listener
from pathlib import Path
from typing import Any

import usb.backend
import usb.core

from firmware_io.errors import BoardConfigError
from firmware_io.usbdux.bus import BusTiming
from firmware_io.usbdux.emulator import EmulatedUsbDux, UsbDuxBackend

DEVICE = 0
"""The token that stands for the one emulated device (and its handle) in the host process."""
BUFFERED = {"bulk_read", "iso_read", "intr_read"}
"""Calls that fill the host's buffer in place."""
CALLS = ("enumerate_devices", "get_device_descriptor", "get_configuration_descriptor",
         "get_interface_descriptor", "get_endpoint_descriptor", "open_device", "close_device",
         "set_configuration", "get_configuration", "claim_interface", "release_interface",
         "set_interface_altsetting", "is_kernel_driver_active", "detach_kernel_driver",
         "attach_kernel_driver", "clear_halt", "reset_device", "ctrl_transfer", "bulk_write",
         "bulk_read", "iso_read")
CODE_NS = 10_000
"""The time code's unit, 10 µs: the 12-bit converter's 4096 codes span 40.96 ms."""
VOLTS_PER_CODE = 0.002


# -- the probe: a converter input that reads its own conversion time --------------------------

def time_code_volts(t_ns: int) -> float:
    """The volts that encode ``t_ns`` modulo 40.96 ms on the ±4.096 V range."""
    return ((t_ns // CODE_NS) % 4096 - 2048) * VOLTS_PER_CODE


def time_code_age_ns(volts: float, now_ns: int) -> int:
    """How long before ``now_ns`` the sample carrying ``volts`` was converted (< 40.96 ms)."""
    code = (round(volts / VOLTS_PER_CODE) + 2048) % 4096
    return ((now_ns // CODE_NS - code) % 4096) * CODE_NS


def time_code_board(channel: int = 6) -> EmulatedUsbDux:
    """A timed board whose AD ``channel`` (the default map's accelerometer) reads the time code
    of the scan being converted; the other inputs read 0 V."""
    bus = BusTiming()
    return EmulatedUsbDux(
        lambda ch: time_code_volts(bus.converting_ns) if ch == channel else 0.0, bus=bus)


# -- the child ----------------------------------------------------------------------------------

def _resolve(factory: str) -> Any:
    module, _, name = factory.partition(":")
    return getattr(importlib.import_module(module), name)


def _path(root: Any, path: str) -> tuple[Any, str]:
    """``"bus.scans_skipped"`` on the board: the object holding the last name, and the name."""
    *parents, name = path.split(".")
    for part in parents:
        root = getattr(root, part)
    return root, name


def _answer(backend: UsbDuxBackend, request: tuple[Any, ...]) -> tuple[Any, ...]:
    op, name, args = request
    try:
        if op == "usb":
            args = list(args)
            buff = None
            if name in BUFFERED:
                buff = args[3] = array.array("B", args[3])
            result = getattr(backend, name)(*args)
            if result is backend.board:
                result = DEVICE
            elif name == "enumerate_devices":
                result = [DEVICE for _ in result]
            return ("ok", result if buff is None else (result, buff.tobytes()))
        target, attr = _path(backend.board, name)
        if op == "get":
            return ("ok", getattr(target, attr))
        if op == "set":
            setattr(target, attr, args[0])
            return ("ok", None)
        return ("ok", getattr(target, attr)(*args))  # "call"
    except usb.core.USBError as exc:
        return ("usb", isinstance(exc, usb.core.USBTimeoutError), exc.strerror,
                exc.backend_error_code, exc.errno)
    except Exception as exc:
        return ("error", f"{name}: {exc!r}")


def _serve_connection(backend: UsbDuxBackend, conn: Connection) -> None:
    with conn:
        while True:
            try:
                request = conn.recv()
            except (EOFError, OSError):
                return
            conn.send(_answer(backend, request))


def _watch_parent(lifeline: Connection) -> None:
    """The child ends with its parent, however the parent ended."""
    with contextlib.suppress(EOFError, OSError):
        lifeline.recv()
    os._exit(0)


def _serve(address: str, authkey: bytes, factory: str, args: tuple[Any, ...],
           lifeline: Connection, ready: Connection) -> None:
    try:
        backend = UsbDuxBackend(_resolve(factory)(*args))
        listener = Listener(address, family="AF_UNIX", authkey=authkey)
    except Exception as exc:
        ready.send(f"{factory}{args}: {exc!r}")
        return
    threading.Thread(target=_watch_parent, args=(lifeline,), daemon=True).start()
    ready.send("")
    while True:
        conn = listener.accept()
        threading.Thread(target=_serve_connection, args=(backend, conn), daemon=True).start()


# -- the host -----------------------------------------------------------------------------------

class EmulatorProcess:
    """A child process running one emulated board built by ``factory(*args)``."""

    def __init__(self, factory: str = "firmware_io.usbdux.remote:time_code_board",
                 *args: Any) -> None:
        self._dir = tempfile.TemporaryDirectory(prefix="usbdux-")
        self.address = str(Path(self._dir.name) / "bus")
        self.authkey = secrets.token_bytes(16)
        context = multiprocessing.get_context("spawn")
        self._lifeline, child_end = context.Pipe()
        ready, child_ready = context.Pipe(duplex=False)
        self.process = context.Process(
            target=_serve, name="usbdux-emulator", daemon=True,
            args=(self.address, self.authkey, factory, args, child_end, child_ready))
        self.process.start()
        child_end.close()
        child_ready.close()
        try:
            problem = ready.recv() if ready.poll(30.0) else "did not start within 30 s"
        except EOFError:
            problem = f"exited with status {self.process.exitcode}"
        if problem:
            self.close()
            raise BoardConfigError(f"the emulated USB-DUX process: {problem}")
        self._local = threading.local()
        self._conns: list[Connection] = []
        self._lock = threading.Lock()

    def connection(self) -> Connection:
        """This thread's connection to the child."""
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = self._local.conn = Client(self.address, family="AF_UNIX",
                                             authkey=self.authkey)
            with self._lock:
                self._conns.append(conn)
        return conn

    def request(self, op: str, name: str, *args: Any) -> Any:
        conn = self.connection()
        conn.send((op, name, args))
        answer = conn.recv()
        if answer[0] == "ok":
            return answer[1]
        if answer[0] == "usb":
            _, timeout, strerror, code, err = answer
            kind = usb.core.USBTimeoutError if timeout else usb.core.USBError
            raise kind(strerror, error_code=code, errno=err)
        raise RuntimeError(f"emulated USB-DUX: {answer[1]}")

    def get(self, path: str) -> Any:
        """An attribute of the board, e.g. ``"bus.scans_skipped"``."""
        return self.request("get", path)

    def set(self, path: str, value: Any) -> None:
        """Set an attribute of the board, e.g. ``set("plugged", False)`` to unplug it."""
        self.request("set", path, value)

    def call(self, path: str, *args: Any) -> Any:
        """Call a method of the board, e.g. ``call("bus.pulse_record", t_ns)``."""
        return self.request("call", path, *args)

    def backend(self) -> RemoteBackend:
        return RemoteBackend(self)

    def close(self) -> None:
        for conn in getattr(self, "_conns", []):
            conn.close()
        self._lifeline.close()  # the child's watcher sees it and exits
        self.process.join(5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self._dir.cleanup()

    def __enter__(self) -> EmulatorProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _forward(name: str) -> Any:
    if name in BUFFERED:
        def call(self: RemoteBackend, *args: Any) -> Any:
            buff = args[3]
            n, data = self.emulator.request("usb", name, *args[:3], buff.tobytes(), *args[4:])
            buff[:] = array.array("B", data)
            return n
    elif name in ("bulk_write", "ctrl_transfer"):
        def call(self: RemoteBackend, *args: Any) -> Any:
            data = args[-2]
            return self.emulator.request("usb", name, *args[:-2],
                                         bytes(data) if data is not None else None, args[-1])
    else:
        def call(self: RemoteBackend, *args: Any) -> Any:
            return self.emulator.request("usb", name, *args)
    call.__name__ = name
    return call


class RemoteBackend(usb.backend.IBackend):
    """pyusb backend whose one device is the emulated board in an :class:`EmulatorProcess`."""

    def __init__(self, emulator: EmulatorProcess) -> None:
        self.emulator = emulator


for _name in CALLS:
    setattr(RemoteBackend, _name, _forward(_name))
