"""Giving the control thread what a real-time loop needs, where the OS permits it.

Each step reports what it did or why not, so the daemon can log it: SCHED_FIFO for the
calling thread, mlockall (no page faults in the tick), optional CPU pinning, a short GIL
switch interval so the control thread wins the GIL back from the log writer within ~0.1 ms
instead of Python's default 5 ms (which alone makes 1 kHz miss ticks), and a CPU wake-up
latency of 0 µs through PM QoS (``/dev/cpu_dma_latency``, as cyclictest does): idle CPUs poll
instead of halting, so waking for the next tick does not wait for a deep C-state or, on a VM,
for the hypervisor to run a halted vCPU again. The request holds while the process lives.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import struct
import sys

MCL_CURRENT, MCL_FUTURE = 1, 2
SWITCH_INTERVAL_S = 1e-4
PM_QOS_DEVICE = "/dev/cpu_dma_latency"
_latency_fd: int | None = None


def hold_wakeup_latency(us: int = 0, device: str = PM_QOS_DEVICE) -> str:
    """Ask the kernel to keep every CPU's wake-up latency at or below ``us`` (PM QoS)."""
    global _latency_fd
    if _latency_fd is None:
        try:
            fd = os.open(device, os.O_WRONLY)
        except OSError as exc:
            return f"CPU wake-up latency not held ({device}: {exc.strerror})"
        os.write(fd, struct.pack("i", us))
        _latency_fd = fd
    return f"CPU wake-up latency held at {us} µs ({device})"


def release_wakeup_latency() -> None:
    """Drop the PM QoS request (closing the device ends it)."""
    global _latency_fd
    if _latency_fd is not None:
        os.close(_latency_fd)
        _latency_fd = None


def enter_realtime(priority: int = 50, cpu: int | None = None, fifo: bool = True,
                   lock_memory: bool = True, wakeup_qos: bool = True) -> list[str]:
    """Call on the control thread before its loop; returns one line per measure."""
    notes = []
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    notes.append(f"GIL switch interval {SWITCH_INTERVAL_S * 1e6:.0f} µs")
    if wakeup_qos:
        notes.append(hold_wakeup_latency())
    if fifo:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            notes.append(f"SCHED_FIFO priority {priority}")
        except (PermissionError, OSError) as exc:
            notes.append(f"SCHED_FIFO not permitted ({exc.strerror or exc}); normal scheduling")
    if lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            notes.append("memory locked (mlockall)")
        else:
            err = ctypes.get_errno()
            notes.append(f"mlockall not permitted ({os.strerror(err)})")
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            notes.append(f"pinned to CPU {cpu}")
        except OSError as exc:
            notes.append(f"CPU {cpu} not available ({exc.strerror})")
    return notes
