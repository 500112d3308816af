"""The pure parts of the PLC link: checksum definition, chunking, machine limits, node maps,
passwords, certificates and ``deltaplan certs``."""
import argparse
import dataclasses
import math
import stat
import struct
import zlib

import numpy as np
import pytest
from asyncua.crypto import uacrypto
from cryptography import x509

from shared.certs import certificate_uri, file_format, load_certificate, write_cert_set
from shared.config import load_robot
from shared.errors import InputError
from shared.plc_interface import NodeMap, PlcState, crc32_of, load_node_map, machine_limits, resolve_password

from deltaplan.commands import certs as certs_cmd
from services.plc_gateway.upload import (
    chunk_samples_for_message,
    iter_chunks,
    plan_upload,
    smooth_test_trajectory,
    unflatten,
)

ROBOT = load_robot()


# ------------------------------------------------------------------ checksum and chunking

def test_crc32_is_zlib_crc_of_little_endian_positions_then_velocities_sample_major():
    rng = np.random.default_rng(0)
    p, v = rng.normal(size=(7, 5)), rng.normal(size=(7, 5))
    data = b"".join(struct.pack("<5d", *row) for row in p) + \
        b"".join(struct.pack("<5d", *row) for row in v)
    assert crc32_of(p, v) == zlib.crc32(data)
    assert crc32_of(np.asfortranarray(p), v.astype(">f8")) == zlib.crc32(data)  # layout-proof
    assert crc32_of(np.zeros((1, 5)), np.zeros((1, 5))) == 0x8E2318E6 == zlib.crc32(bytes(80))
    # the test vector of docs/plc-interface.md
    doc_p = np.array([[1.0, 2.0, 3.0, 4.0, 5.0], [6.0, 7.0, 8.0, 9.0, 10.0]])
    doc_v = np.array([[0.5, -0.5, 0.0, 0.0, 0.0], [0.25, 0.0, 0.0, 0.0, -1.0]])
    assert crc32_of(doc_p, doc_v) == 0x08CA383A


def test_chunks_cover_the_trajectory_in_order():
    p, v = smooth_test_trajectory(machine_limits(ROBOT), 2345, ROBOT.cycle)
    plan = plan_upload(p, v, 1000)
    chunks = list(iter_chunks(plan))
    assert [(c.offset, c.count) for c in chunks] == [(0, 1000), (1000, 1000), (2000, 345)]
    assert plan.chunk_count == 3 and plan.payload_bytes == 2345 * 80
    assert np.array_equal(np.vstack([unflatten(c.positions) for c in chunks]), p)
    assert np.array_equal(np.vstack([unflatten(c.velocities) for c in chunks]), v)
    assert plan.crc32 == crc32_of(p, v)
    with pytest.raises(ValueError, match="at least 1 sample"):
        plan_upload(p, v, 0)
    with pytest.raises(ValueError, match="multiple of 5"):
        unflatten([1.0, 2.0])


def test_chunk_size_fits_the_message_size():
    assert chunk_samples_for_message(0) > 10**6
    n = chunk_samples_for_message(65536)
    assert n * 80 + 4096 <= 65536 and (n + 1) * 80 + 4096 > 65536


def test_test_trajectory_is_smooth_and_inside_the_limits():
    lim = machine_limits(ROBOT)
    p, v = smooth_test_trajectory(lim, 20000, ROBOT.cycle)
    assert (p >= np.array(lim.position_min)).all() and (p <= np.array(lim.position_max)).all()
    assert (np.abs(v) <= np.array(lim.velocity_max)).all()
    assert np.allclose(np.diff(p, axis=0) / ROBOT.cycle, 0.5 * (v[1:] + v[:-1]),
                       rtol=1e-3, atol=1e-3 * np.abs(v).max())


# ------------------------------------------------------------------ machine limits

def test_machine_limits_of_the_default_robot():
    lim = machine_limits(ROBOT)
    deg = 180 / math.pi
    assert lim.position_max[0] == pytest.approx(1.2 * 55 * deg)
    assert lim.position_min[0] == pytest.approx(-1.0 * 55 * deg)
    assert lim.position_max[3] == pytest.approx(2 * math.pi * 28.11 * deg)
    # A5: m5 = deg * (19.5 q5 + q4): the box of the coupled shaft
    assert lim.position_max[4] == pytest.approx((19.5 * math.pi / 2 + 2 * math.pi) * deg)
    assert lim.velocity_max[0] == pytest.approx(3 * 55 * deg)
    assert lim.velocity_max[3] == pytest.approx(5 * 28.11 * deg)
    assert lim.velocity_max[4] == pytest.approx(78 * deg)        # the shaft limit itself


def test_machine_limits_with_offsets_rad_and_a_non_proportional_coupling():
    m = list(ROBOT.machine)
    m[0] = dataclasses.replace(m[0], unit="rad", offset=10.0, gear=-55.0)
    m[4] = dataclasses.replace(m[4], coupling=0.5)
    lim = machine_limits(dataclasses.replace(ROBOT, machine=tuple(m)))
    assert lim.position_min[0] == pytest.approx(-55 * 1.2 + 10) and lim.position_max[0] == pytest.approx(65.0)
    vq5 = (78 + 5) / 19.5                                        # q5 speed bound from the shaft
    assert lim.velocity_max[4] == pytest.approx((19.5 * vq5 + 0.5 * 5) * 180 / math.pi)


# ------------------------------------------------------------------ node maps

def test_default_node_ids():
    nm = NodeMap()
    assert nm.node_id("DeltaRobot") == "nsu=urn:deltaplan:plc;s=DeltaRobot"
    assert nm.node_id("WriteChunk") == "nsu=urn:deltaplan:plc;s=DeltaRobot.WriteChunk"
    assert nm.state_of(7) is PlcState.Fault


def test_node_map_file(tmp_path):
    f = tmp_path / "twincat.toml"
    f.write_text('[nodes]\nnamespace_uri = "urn:BeckhoffAutomation:Ua:PLC1"\n'
                 'DeltaRobot = "s=MAIN.fbDelta"\nState = "ns=4;s=MAIN.fbDelta.nState"\n'
                 'LastError = ""\n[states]\nFault = 99\n')
    nm = load_node_map(f)
    assert nm.node_id("DeltaRobot") == "nsu=urn:BeckhoffAutomation:Ua:PLC1;s=MAIN.fbDelta"
    assert nm.node_id("State") == "ns=4;s=MAIN.fbDelta.nState"
    assert nm.node_id("Commit") == "nsu=urn:BeckhoffAutomation:Ua:PLC1;s=DeltaRobot.Commit"
    assert nm.node_id("LastError") == ""
    assert nm.state_of(99) is PlcState.Fault
    with pytest.raises(ValueError):
        nm.state_of(7)
    assert load_node_map(None) == NodeMap()


@pytest.mark.parametrize("text, match", [
    ('[nodes]\nStatus = "s=x"\n', "nodes.Status: unknown element"),
    ('[nodes]\nState = 3\n', "nodes.State: must be a node-id string"),
    ('[nodes]\nCommit = ""\n', "nodes.Commit: is mandatory"),
    ('[states]\nIdle = 7\n', "states: two states share one value"),
    ('[states]\nBusy = 9\n', "states.Busy: unknown state"),
    ('[node]\n', "node: unknown table"),
    ('[nodes\n', "not valid TOML"),
])
def test_bad_node_map_names_file_and_field(tmp_path, text, match):
    f = tmp_path / "map.toml"
    f.write_text(text)
    with pytest.raises(InputError, match=match) as info:
        load_node_map(f)
    assert str(f) in str(info.value)


def test_password_from_file_or_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("DELTAPLAN_PLC_PASSWORD", "env-secret")
    assert resolve_password() == "env-secret"
    f = tmp_path / "pw"
    f.write_text("file-secret\nignored\n")
    assert resolve_password(f) == "file-secret"
    with pytest.raises(InputError, match="cannot read password file"):
        resolve_password(tmp_path / "missing")
    monkeypatch.delenv("DELTAPLAN_PLC_PASSWORD")
    assert resolve_password() is None


# ------------------------------------------------------------------ certificates

def _run_certs(*argv):
    parser = argparse.ArgumentParser()
    certs_cmd.register(parser.add_subparsers())
    args = parser.parse_args(["certs", *argv])
    return args.func(args)


def test_certs_command_writes_a_ca_less_set(tmp_path, capsys):
    out = tmp_path / "c"
    assert _run_certs("--out", str(out), "--names", "plc,gateway,console", "--hosts", "localhost,10.0.0.5") == 0
    text = capsys.readouterr().out
    assert f"certificates in {out}/" in text and str(out / "plc.der") in text
    assert f"server side: --cert {out / 'plc.der'} --key {out / 'plc.key'}" in text
    for name in ("plc", "gateway", "console"):
        cert = load_certificate(out / f"{name}.der")
        assert load_certificate(out / f"{name}.pem") == cert
        assert certificate_uri(cert) == f"urn:deltaplan:{name}"
        assert cert.issuer == cert.subject                       # self-signed, no CA
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert "localhost" in san.get_values_for_type(x509.DNSName)
        assert str(san.get_values_for_type(x509.IPAddress)[0]) == "10.0.0.5"
        assert stat.S_IMODE((out / f"{name}.key").stat().st_mode) == 0o600
        assert file_format(out / f"{name}.key") == "pem" and file_format(out / f"{name}.der") == "der"
        # asyncua's own check (validity, application URI, host name) finds nothing to complain about
        assert uacrypto.check_certificate(cert, f"urn:deltaplan:{name}", "localhost") is False
        assert cert.public_key().key_size == 2048
    with pytest.raises(InputError, match="exists; pass --force"):
        _run_certs("--out", str(out), "--names", "plc")
    assert _run_certs("--out", str(out), "--names", "plc", "--force") == 0


def test_bad_certificate_names(tmp_path):
    with pytest.raises(InputError, match="repeat"):
        write_cert_set(tmp_path, ["a", "a"])
    with pytest.raises(InputError, match="plain file name"):
        write_cert_set(tmp_path, ["../x"])
    with pytest.raises(InputError, match="not a certificate"):
        (tmp_path / "junk.der").write_bytes(b"junk")
        load_certificate(tmp_path / "junk.der")
