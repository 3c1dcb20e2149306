"""The local wire protocol: messages round-trip exactly, foreign datagrams are refused."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from rbc.device import OSL
from realtime.protocol import (
    PROTOCOL_LSB,
    Codec,
    Command,
    Enable,
    Hello,
    Mode,
    ProtocolError,
    Sample,
    Status,
    check_local,
    encode_counts,
    peek_joints,
)
from realtime.sim_device import count_resolution
from tests.utils import LEG_URDF


@pytest.mark.parametrize("n", [1, 3, 7])
def test_messages_round_trip(n):
    """Every message kind decodes to what was encoded, bit for bit, for any joint count."""
    rng = np.random.default_rng(n)
    codec = Codec(n)
    counts = rng.integers(-(2**40), 2**40, n)
    tau = rng.normal(size=n) * 100
    truth = rng.normal(size=2 * n)
    valid = rng.random(n) < 0.5
    status = Status.ENABLED | Status.COMMAND_LATE
    data = codec.sample(-17, -17_000_000, status, valid, 41, counts, tau, truth)
    assert peek_joints(data) == n
    sample = codec.decode(data)
    assert isinstance(sample, Sample)
    assert (sample.seq, sample.t_ns, sample.status, sample.command_seq) == (
        -17,
        -17_000_000,
        status,
        41,
    )
    np.testing.assert_array_equal(sample.counts, counts)
    np.testing.assert_array_equal(sample.tau, tau)
    np.testing.assert_array_equal(sample.truth, truth)
    np.testing.assert_array_equal(sample.valid, valid)
    assert (sample.stepped_ns, sample.sent_ns) == (0, 0)  # a device that does not say
    stamped = codec.decode(
        codec.sample(5, 5, status, valid, 4, counts, tau, truth, 2**61, 2**61 + 3)
    )
    assert (stamped.stepped_ns, stamped.sent_ns) == (2**61, 2**61 + 3)
    np.testing.assert_array_equal(stamped.truth, truth)
    command = codec.decode(codec.command(9, Mode.DISABLE, tau))
    assert isinstance(command, Command) and command.seq == 9 and command.mode is Mode.DISABLE
    np.testing.assert_array_equal(command.u, tau)
    hello = codec.decode(codec.hello(1_000_000, np.abs(tau), 1234))
    assert isinstance(hello, Hello) and (hello.n, hello.period_ns, hello.pid) == (
        n,
        1_000_000,
        1234,
    )
    assert codec.decode(codec.enable(5, 7)) == Enable(5, 7)


def test_foreign_datagrams_are_refused():
    """Wrong magic, a wrong joint count or a truncated message raise ProtocolError."""
    codec = Codec(3)
    good = codec.command(1, Mode.TORQUE, np.zeros(3))
    with pytest.raises(ProtocolError, match="magic"):
        codec.decode(b"XXXX" + good[4:])
    with pytest.raises(ProtocolError, match="2 joints"):
        codec.decode(Codec(2).command(1, Mode.TORQUE, np.zeros(2)))
    with pytest.raises(ProtocolError, match="bytes"):
        codec.decode(good[:-1])
    with pytest.raises(ProtocolError, match="shorter"):
        codec.decode(b"RB")


def test_only_loopback_addresses():
    """Devices talk on 127.0.0.1 only; any other host is refused naming it."""
    assert check_local(("127.0.0.1", 5000)) == ("127.0.0.1", 5000)
    for host in ("0.0.0.0", "192.168.1.2", "localhost"):
        with pytest.raises(ProtocolError, match=r"127\.0\.0\.1"):
            check_local((host, 5000))


def test_counts_carry_the_device_models_resolution():
    """Positions quantised by the device model survive counts × resolution exactly."""
    from rbc.model import RobotModel

    robot = RobotModel.from_urdf(LEG_URDF)
    lsb = count_resolution(robot, OSL)
    np.testing.assert_array_equal(lsb, [5e-6, 2 * np.pi / 2**14, 2 * np.pi / 2**14])
    q = OSL.device(robot).quantise(np.array([0.0123456, 1.1301, -0.2345]))
    np.testing.assert_array_equal(encode_counts(q, lsb) * lsb, q)
    ideal = count_resolution(robot, OSL.with_(encoder_bits=None, linear_step=0.0))
    assert np.all(ideal == PROTOCOL_LSB)


def test_decoded_arrays_are_each_samples_own():
    """Two decodes of one datagram share no array: changing one leaves the other."""
    codec = Codec(3)
    valid = np.array([True, False, True])
    data = codec.sample(3, 3, Status.ENABLED, valid, 2, np.arange(1, 4), np.ones(3), np.ones(6))
    first, second = codec.decode(data), codec.decode(data)
    for name in ("valid", "counts", "tau", "truth"):
        getattr(first, name)[0] = 0
        assert getattr(second, name)[0] == getattr(codec.decode(data), name)[0] != 0, name
    np.testing.assert_array_equal(second.valid, valid)
    assert second.status is Status.ENABLED and type(second.status) is Status


def test_the_link_drains_every_queued_sample_and_keeps_the_newest():
    """Three samples queued: the read returns the newest and keeps the stamps of all three.

    The next read without a new sample is not fresh.
    """
    from realtime.link import DeviceLink
    from realtime.protocol import Hello, local_socket

    n = 2
    device, loop = local_socket(), local_socket()
    device.connect(loop.getsockname())
    loop.connect(device.getsockname())
    link = DeviceLink(loop, Hello(n, 1_000_000, np.full(n, 0.5), 0), 1e-3)
    codec = Codec(n)
    try:
        for seq in (4, 6, 5):  # the late one last: it never replaces a newer one
            counts, valid, zeros = np.full(n, seq), np.ones(n, bool), np.zeros(n)
            data = codec.sample(seq, seq * 10**6, Status.ENABLED, valid, seq - 1, counts, zeros,
                                np.zeros(2 * n), 7 * seq, 9 * seq)  # fmt: skip
            device.send(data)
        time.sleep(0.05)
        reading = link.read()
        assert reading.fresh and reading.seq == 6 and reading.t == 6e-3
        np.testing.assert_array_equal(reading.q, [3.0, 3.0])
        for seq in (4, 5, 6):
            assert link.stamps_of(seq)[:2] == (7 * seq, 9 * seq)
        assert not link.read().fresh
        assert link.stamps_of(7) is None
    finally:
        device.close()
        loop.close()


@pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
    reason="needs CPU affinity and two CPUs",
)
def test_a_device_process_leaves_the_loops_cpu_unless_pinned_there():
    """An unpinned device process leaves the loop's CPU; one pinned to it stays."""
    from realtime.link import DeviceLink
    from realtime.protocol import Hello, local_socket

    allowed = os.sched_getaffinity(0)
    cpu = max(allowed)
    for pinned in (None, {cpu}):
        process = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
        sock = local_socket()
        try:
            if pinned is not None:
                os.sched_setaffinity(process.pid, pinned)
            link = DeviceLink(sock, Hello(1, 1_000_000, np.ones(1), process.pid), 1e-3, process)
            link.avoid_cpu(cpu)
            want = allowed - {cpu} if pinned is None else pinned
            assert os.sched_getaffinity(process.pid) == want
        finally:
            process.kill()
            process.wait()
            sock.close()
