"""The router's access policy on a TLS bus: who may put what (docs/security.md)."""
from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from shared import keys

#: Who may put what (the run kinds of each identity's outputs).  Every authenticated identity
#: may subscribe, query and receive everything under ``deltaplan/**``; see docs/security.md.
PUT_RIGHTS: dict[str, tuple[str, ...]] = {
    "commands": ("request", "upload", "execute", "abort", "stream", "command"),
    "segmenter": ("segments", "error"),
    "timescaler": ("task", "task_window", "ack", "error"),
    "kinematics": ("joint", "report", "joint_window", "error"),
    "plc_gateway": ("status", "trace", "error"),
}
OPERATORS = ("operator", "console")
#: the identity of ``deltaplan replay`` (an observation replay): it may put only the replay key
#: space ``deltaplan/<robot>/replay/**``, which no service consumes
REPLAY_IDENTITY = "replay"
SERVICES = ("segmenter", "timescaler", "kinematics", "recorder", "plc_gateway", "console")


def _run_keys(robot: str, kinds: Iterable[str]) -> list[str]:
    return [f"{keys.ROOT}/{robot}/run/*/{k}" for k in kinds]


def access_policy(robot: str = "*", *, operators: Iterable[str] = OPERATORS) -> dict[str, Any]:
    """The router's ``access_control`` section: default deny; what each certificate common
    name may do (docs/security.md has the table):

    * every authenticated identity: subscribe, query, liveliness subscribe / query on
      ``deltaplan/**``, and receive (egress) everything there;
    * ``operators`` (``operator``, ``console``): put the commands ``request``, ``upload``,
      ``execute``, ``abort``, the stream requests and commands ``stream``, ``command``, and
      replays (``deltaplan/<robot>/replay/**``); never a stage's
      or the gateway's outputs;
    * ``replay`` (``deltaplan replay``): put replays only;
    * each stage its outputs and ``error``; ``plc_gateway`` ``status``, ``trace``, ``error``,
      progress;
    * the services (and the console) their liveliness tokens and queryables (``alive``, the
      gateway's ``trace``) and the replies to them;
    * anything else, including every put of a certificate not named here (``recorder``,
      ``supervisor`` or any other CN the CA signed), is denied."""
    ops = list(operators)
    everything = [f"{keys.ROOT}/**"]
    progress = [f"{keys.ROOT}/{robot}/progress"]
    replays = [f"{keys.ROOT}/{robot}/{keys.REPLAY}/**"]
    rules = [
        {"id": "deliver", "permission": "allow", "flows": ["egress"],
         "messages": ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                      "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"],
         "key_exprs": everything},
        {"id": "observe", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber", "query", "declare_liveliness_subscriber",
                      "liveliness_query"],
         "key_exprs": everything},
        {"id": "serve", "permission": "allow", "flows": ["ingress"],
         "messages": ["liveliness_token", "declare_queryable", "reply"], "key_exprs": everything},
        {"id": "put-commands", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
         "key_exprs": _run_keys(robot, PUT_RIGHTS["commands"]) + replays},
        {"id": "put-replays", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
         "key_exprs": replays},
    ]
    tls = {"link_protocols": ["tls"]}      # a client on another link has no certificate
    subjects = [{"id": "authenticated", **tls},
                {"id": "operators", "cert_common_names": ops, **tls},
                {"id": "services", "cert_common_names": list(SERVICES), **tls},
                {"id": "replayers", "cert_common_names": [REPLAY_IDENTITY], **tls}]
    policies = [{"id": "everyone-observes", "rules": ["deliver", "observe"],
                 "subjects": ["authenticated"]},
                {"id": "services-serve", "rules": ["serve"], "subjects": ["services"]},
                {"id": "operators-command", "rules": ["put-commands"], "subjects": ["operators"]},
                {"id": "replayers-replay", "rules": ["put-replays"], "subjects": ["replayers"]}]
    # the recorder: its own health key only (the Alive when its health changes, an Error when
    # it cannot write or drops messages)
    rules.append({"id": "put-recorder", "permission": "allow", "flows": ["ingress"],
                  "messages": ["put"], "key_exprs": [f"{keys.ROOT}/{robot}/health/recorder"]})
    subjects.append({"id": "recorder", "cert_common_names": ["recorder"], **tls})
    policies.append({"id": "recorder-health", "rules": ["put-recorder"], "subjects": ["recorder"]})
    for name in ("segmenter", "timescaler", "kinematics", "plc_gateway"):
        extra = progress if name == "plc_gateway" else []
        rules.append({"id": f"put-{name}", "permission": "allow", "flows": ["ingress"],
                      "messages": ["put"], "key_exprs": _run_keys(robot, PUT_RIGHTS[name]) + extra})
        subjects.append({"id": name, "cert_common_names": [name], **tls})
        policies.append({"id": f"{name}-outputs", "rules": [f"put-{name}"], "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
