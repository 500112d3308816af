# deltaplan as containers: one Zenoh router (the zenohd image) and one container per service,
# all from the one image the Dockerfile builds.  Distributed use: see docs/deployment.md.
#
#   docker compose build
#   deltaplan console --set-password --password-file certs/console-users   # once: the console's
#                                          # operator (add --user NAME --role viewer for others)
#   docker compose up                      # planning + recorder + gateway + console
#   docker compose --profile sim up        # ... plus the simulated PLC
#
# Endpoints come from the environment (or an .env file beside this one):
#   DELTAPLAN_ENDPOINT       Zenoh router the services connect to   (default tcp/router:7447)
#   DELTAPLAN_PLC_ENDPOINT   OPC UA endpoint of the PLC             (default opc.tcp://plc_sim:4840)
#   DELTAPLAN_ROUTER_PORT, DELTAPLAN_CONSOLE_PORT   host ports       (7447, 8080)
#   DELTAPLAN_PLC_PASSWORD   the PLC user's password (secure OPC UA link)

x-deltaplan: &deltaplan
  image: deltaplan:latest
  environment: &env
    DELTAPLAN_ENDPOINT: ${DELTAPLAN_ENDPOINT:-tcp/router:7447}
  depends_on:
    - router
  restart: unless-stopped
  init: true
  stop_signal: SIGTERM
  stop_grace_period: 10s

services:
  router:
    image: eclipse/zenohd:${ZENOH_VERSION:-1.10.2}
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports:
      - "${DELTAPLAN_ROUTER_PORT:-7447}:7447"
    restart: unless-stopped

  segmenter:
    <<: *deltaplan
    build:
      context: .
      dockerfile: Dockerfile
    command: ["python", "-m", "services.segmenter"]

  timescaler:
    <<: *deltaplan
    command: ["python", "-m", "services.timescaler"]

  kinematics:
    <<: *deltaplan
    command: ["python", "-m", "services.kinematics"]

  recorder:
    <<: *deltaplan
    command: ["python", "-m", "services.recorder", "--recordings", "/recordings"]
    volumes:
      - recordings:/recordings

  plc_gateway:
    <<: *deltaplan
    # --executed-file: the runs executed or aborted, never sent to the PLC again; on a volume so
    # that a new container remembers them (docs/security.md, "Replay is an observation tool")
    command: ["python", "-m", "services.plc_gateway", "--certs", "/certs",
              "--executed-file", "/state/plc_gateway.executed"]
    volumes:
      - ./certs:/certs:ro
      - gateway_state:/state
    environment:
      <<: *env
      DELTAPLAN_PLC_ENDPOINT: ${DELTAPLAN_PLC_ENDPOINT:-opc.tcp://plc_sim:4840}
      DELTAPLAN_PLC_PASSWORD: ${DELTAPLAN_PLC_PASSWORD:-}

  console:
    <<: *deltaplan
    # Off loopback the console needs its users file (salted scrypt hashes; docs/security.md);
    # without certs/console-users compose stops at once naming the missing secret.  HTTPS:
    # see docs/security.md for the --tls-cert / --tls-key override.
    command: ["python", "-m", "services.console", "--host", "0.0.0.0", "--port", "8080",
              "--recordings", "/recordings", "--password-file", "/run/secrets/console_users"]
    ports:
      - "${DELTAPLAN_CONSOLE_PORT:-8080}:8080"
    volumes:
      - recordings:/recordings:ro
    secrets:
      - console_users

  plc_sim:
    <<: *deltaplan
    profiles: ["sim"]
    depends_on: []
    # Secure OPC UA: certificates made by `deltaplan certs certs` (server.der / server.key,
    # trusting the other *.der) and the password from the environment.
    command: ["python", "-m", "services.plc_sim", "--plc-endpoint", "opc.tcp://0.0.0.0:4840",
              "--certs", "/certs"]
    environment:
      DELTAPLAN_PLC_PASSWORD: ${DELTAPLAN_PLC_PASSWORD:-}
    volumes:
      - ./certs:/certs:ro
    expose:
      - "4840"

volumes:
  recordings:
  gateway_state:

secrets:
  console_users:
    file: ./certs/console-users
