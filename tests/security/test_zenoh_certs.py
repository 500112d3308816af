"""`deltaplan certs --zenoh`: a CA, the router's server certificate (SANs of every name and
address clients use) and one client certificate per identity (its CN is what the router's
access control matches), keys private; adding identities later reuses the CA."""
import argparse
import ipaddress
import stat

import pytest
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID

from shared.certs import ZENOH_IDENTITIES, common_name, load_certificate, write_zenoh_set
from shared.errors import InputError

from deltaplan.commands import certs as certs_cmd


def _ext(cert, cls):
    return cert.extensions.get_extension_for_class(cls).value


def _verify(cert, ca) -> None:
    cert.verify_directly_issued_by(ca)       # signature, issuer name (raises if not)


def test_the_set_chains_to_one_ca_with_the_right_usages(tmp_path):
    written = write_zenoh_set(tmp_path, ZENOH_IDENTITIES, hosts=["localhost", "127.0.0.1", "router"])
    assert [f.name for f in written] == ["ca", "router", *ZENOH_IDENTITIES]
    ca = load_certificate(tmp_path / "ca.pem")
    assert _ext(ca, x509.BasicConstraints).ca and _ext(ca, x509.KeyUsage).key_cert_sign
    router = load_certificate(tmp_path / "router.pem")
    _verify(router, ca)
    assert common_name(router) == "router" and not _ext(router, x509.BasicConstraints).ca
    assert ExtendedKeyUsageOID.SERVER_AUTH in _ext(router, x509.ExtendedKeyUsage)
    san = _ext(router, x509.SubjectAlternativeName)
    assert set(san.get_values_for_type(x509.DNSName)) == {"localhost", "router"}
    assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("127.0.0.1")]
    for name in ZENOH_IDENTITIES:
        cert = load_certificate(tmp_path / f"{name}.pem")
        _verify(cert, ca)
        assert common_name(cert) == name
        eku = _ext(cert, x509.ExtendedKeyUsage)
        assert ExtendedKeyUsageOID.CLIENT_AUTH in eku and ExtendedKeyUsageOID.SERVER_AUTH not in eku
        assert not _ext(cert, x509.BasicConstraints).ca
    for key in tmp_path.glob("*.key"):
        assert stat.S_IMODE(key.stat().st_mode) == 0o600, key
    assert stat.S_IMODE(tmp_path.stat().st_mode) == 0o700


def test_adding_an_identity_reuses_the_ca_and_refuses_to_overwrite(tmp_path):
    write_zenoh_set(tmp_path, ["operator"])
    ca_before = (tmp_path / "ca.pem").read_bytes()
    router_before = (tmp_path / "router.pem").read_bytes()
    written = write_zenoh_set(tmp_path, ["hostb-operator"])
    assert [f.name for f in written] == ["ca", "hostb-operator"]
    assert (tmp_path / "ca.pem").read_bytes() == ca_before
    assert (tmp_path / "router.pem").read_bytes() == router_before
    _verify(load_certificate(tmp_path / "hostb-operator.pem"), load_certificate(tmp_path / "ca.pem"))
    with pytest.raises(InputError, match="exists; pass --force"):
        write_zenoh_set(tmp_path, ["operator"])
    write_zenoh_set(tmp_path, ["operator"], overwrite=True)        # a new CA
    assert (tmp_path / "ca.pem").read_bytes() != ca_before
    for bad in (["ca"], ["router"], ["a", "a"], ["../x"]):
        with pytest.raises(InputError):
            write_zenoh_set(tmp_path / "other", bad)


def test_certs_command_with_zenoh(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    certs_cmd.register(parser.add_subparsers())
    out = tmp_path / "z"
    args = parser.parse_args(["certs", "--zenoh", "--out", str(out), "--names", "operator,plc_gateway",
                              "--hosts", "10.0.0.5,router"])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert f"Zenoh TLS certificates in {out}/" in text and "CN 'plc_gateway'" in text
    assert "DELTAPLAN_TLS_DIR=" in text
    san = _ext(load_certificate(out / "router.pem"), x509.SubjectAlternativeName)
    assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("10.0.0.5")]
    assert sorted(p.name for p in out.iterdir()) == sorted(
        f"{n}.{e}" for n in ("ca", "router", "operator", "plc_gateway") for e in ("pem", "key"))
