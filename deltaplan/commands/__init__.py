"""The subcommands of ``deltaplan``: :data:`COMMANDS` names each with its one line of help.

``deltaplan.commands.<name>`` holds the command's ``register(subparsers)``, which adds the
parser ``<name>`` (options, ``func(args) -> int``).  The command line imports only the module
of the command it runs (``deltaplan --help`` none), so a command's heavy imports (numpy, Zenoh,
OPC UA, matplotlib...) cost nothing to the others.  Adding a command: its module here and its
line in :data:`COMMANDS` (tests/deltaplan/test_cli_imports.py checks that both exist); a name
with ``-`` lives in the module with ``_`` (``plc-check``: ``plc_check.py``).
"""

#: name -> the line ``deltaplan --help`` shows for it (alphabetical, as listed)
COMMANDS: dict[str, str] = {
    "certs": "make self-signed OPC UA certificates for the PLC link",
    "compare": "align measured points (laser tracker) to the planned path by a rigid transform "
               "and report the deviations",
    "console": "serve the web console (points, segments, trajectory, runs) on "
               "http://127.0.0.1:8080; --set-password adds a user",
    "demo": "the main job end to end: start the stack, plan the pick-and-place, upload, "
            "execute, report the deviation, stop",
    "echo": "print the messages passing on the bus",
    "fk": "forward kinematics: joints (q1..q5 [+ dq, ddq]) to TCP",
    "frame": "work-object frames: calibrate one from three measured points, show a frames file",
    "ik": "inverse kinematics: TCP (x, y, z, q4, q5 [+ vel, acc]) to joints",
    "plan": "plan a points file in process and write trajectory.csv, machine.csv, report.json",
    "plc-check": "run the PLC interface's conformance suite against a PLC (simulated or real) "
                 "and print a pass / fail table; --allow-motion for the clauses that move",
    "plc-nodeset": "write the PLC interface as OPC UA NodeSet2 XML (from the simulated PLC's "
                   "address space) for OPC UA modelling tools",
    "replay": "publish a recorded run's observations again, as a replay (never its commands); --replan plans it again",
    "robot": "validate a robot config and print a summary",
    "runs": "list the recorded runs",
    "status": "list the services alive on the bus",
    "stream": "plan a points file in windows and stream it to the PLC while it is planned; "
              "--execute moves the robot (without: a dry run)",
    "submit": "plan through the running services (deltaplan up) and write the files; "
              "--upload / --execute send the run to the PLC",
    "trace": "write the actual motion (PLC trace, TCP from FK) of an executed run as CSV",
    "up": "start the router and every service on this machine",
}
