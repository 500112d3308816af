"""Opening and closing a Zenoh session (client or router mode)."""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

import zenoh

from shared.bus.config import client_config, is_tls, resolve_endpoint, resolve_identity, router_config
from shared.bus.liveliness import _AliveHub
from shared.errors import TransportError


@contextmanager
def open_session(endpoint: str | None = None, *, mode: str = "client",
                 listen: str | Iterable[str] | None = None,
                 multicast: bool = False, identity: str | None = None,
                 tls_dir: str | Path | None = None) -> Iterator[zenoh.Session]:
    """A Zenoh session, closed on exit.  Client mode connects to ``endpoint``; router mode
    listens on ``listen`` (default: the endpoint).  On a ``tls/`` endpoint the session is
    ``identity`` (:func:`resolve_identity`) with the certificates in ``tls_dir`` (default
    ``$DELTAPLAN_TLS_DIR``).  Raises :class:`TransportError` (:class:`InputError` for a
    missing certificate)."""
    if mode == "client":
        ep = resolve_endpoint(endpoint)
        conf = client_config(ep, multicast=multicast, identity=identity, tls_dir=tls_dir)
        what = f"cannot reach the Zenoh router at {ep}"
        if is_tls(ep):
            what += (f" as {resolve_identity(identity)!r} (TLS: is the router's certificate "
                     f"signed by the same CA, and this one?)")
    elif mode == "router":
        eps = listen if listen is not None else resolve_endpoint(endpoint)
        conf = router_config(eps, multicast=multicast, tls_dir=tls_dir)
        what = f"cannot listen on {eps if isinstance(eps, str) else ', '.join(eps)}"
    else:
        raise ValueError(f"mode must be 'client' or 'router', got {mode!r}")
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        first = str(exc).split(" at ")[0].strip()
        raise TransportError(f"{what} ({first})", endpoint=str(endpoint or listen)) from None
    try:
        yield session
    finally:
        _AliveHub.forget(session)
        try:
            session.close()
        except Exception:  # pragma: no cover  # noqa: BLE001 - closing never matters more than the cause
            pass
