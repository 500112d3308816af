# deltaplan as containers: one Zenoh router (the zenohd image, configured by
# deploy/zenohd.json5: mutual TLS, the access policy on) and one container per service, all from
# the one image the Dockerfile builds.  Step by step, and across hosts: docs/deployment.md.
#
#   docker compose build
#   deltaplan certs --zenoh --out certs/zenoh   # once: the bus's CA, the router's and each
#                                               # service's certificate (docs/security.md)
#   deltaplan certs --out certs                 # once: OPC UA (server = the PLC, gateway)
#   deltaplan console --set-password --password-file certs/console-users   # once: the console's
#                                          # operator (add --user NAME --role viewer for others)
#   DELTAPLAN_PLC_ENDPOINT=opc.tcp://192.168.0.10:4840 docker compose up    # the real PLC
#   DELTAPLAN_PLC_ENDPOINT=opc.tcp://plc_sim:4840 docker compose --profile sim up   # simulated
#
# Endpoints come from the environment (or an .env file beside this one):
#   DELTAPLAN_PLC_ENDPOINT   OPC UA endpoint of the PLC: REQUIRED (opc.tcp://plc_sim:4840 with
#                            --profile sim); compose stops at once naming it when unset
#   DELTAPLAN_ENDPOINT       Zenoh router the services connect to   (default tls/router:7447)
#   DELTAPLAN_ROUTER_PORT, DELTAPLAN_CONSOLE_PORT   host ports       (7447, 8080)
#   DELTAPLAN_PLC_PASSWORD   the PLC user's password (secure OPC UA link)
#
# Health: each deltaplan service's healthcheck is `deltaplan status --service NAME` (its
# liveliness token on the router; exit 4 when absent).  The zenohd image has no tool to check
# itself with: the services wait for it to start, and their healthchecks pass only through it.

x-deltaplan: &deltaplan
  image: deltaplan:latest
  environment: &env
    DELTAPLAN_ENDPOINT: ${DELTAPLAN_ENDPOINT:-tls/router:7447}
    DELTAPLAN_TLS_DIR: /certs/zenoh
  depends_on:
    router:
      condition: service_started
  restart: unless-stopped
  init: true
  stop_signal: SIGTERM
  stop_grace_period: 10s

x-healthcheck: &healthcheck
  interval: 10s
  timeout: 10s
  retries: 3
  start_period: 30s

services:
  router:
    image: eclipse/zenohd:${ZENOH_VERSION:-1.10.2}
    command: ["-c", "/etc/zenohd/zenohd.json5"]
    ports:
      - "${DELTAPLAN_ROUTER_PORT:-7447}:7447"
    volumes:
      - ./deploy/zenohd.json5:/etc/zenohd/zenohd.json5:ro
      - ./certs/zenoh/ca.pem:/certs/zenoh/ca.pem:ro
      - ./certs/zenoh/router.pem:/certs/zenoh/router.pem:ro
      - ./certs/zenoh/router.key:/certs/zenoh/router.key:ro
    restart: unless-stopped

  recorder:
    <<: *deltaplan
    command: ["python", "-m", "services.recorder", "--recordings", "/recordings"]
    environment: {<<: *env, DELTAPLAN_IDENTITY: recorder}
    volumes:
      - recordings:/recordings
      - ./certs/zenoh/ca.pem:/certs/zenoh/ca.pem:ro
      - ./certs/zenoh/recorder.pem:/certs/zenoh/recorder.pem:ro
      - ./certs/zenoh/recorder.key:/certs/zenoh/recorder.key:ro
    healthcheck:
      <<: *healthcheck
      test: ["CMD", "deltaplan", "status", "--service", "recorder", "--timeout", "5"]

  segmenter:
    <<: *deltaplan
    build:
      context: .
      dockerfile: Dockerfile
    command: ["python", "-m", "services.segmenter"]
    environment: {<<: *env, DELTAPLAN_IDENTITY: segmenter}
    depends_on: &after-recorder
      router:
        condition: service_started
      recorder:
        condition: service_healthy     # every run recorded from its first message
    volumes:
      - ./certs/zenoh/ca.pem:/certs/zenoh/ca.pem:ro
      - ./certs/zenoh/segmenter.pem:/certs/zenoh/segmenter.pem:ro
      - ./certs/zenoh/segmenter.key:/certs/zenoh/segmenter.key:ro
    healthcheck:
      <<: *healthcheck
      test: ["CMD", "deltaplan", "status", "--service", "segmenter", "--timeout", "5"]

  timescaler:
    <<: *deltaplan
    command: ["python", "-m", "services.timescaler"]
    environment: {<<: *env, DELTAPLAN_IDENTITY: timescaler}
    depends_on: *after-recorder
    volumes:
      - ./certs/zenoh/ca.pem:/certs/zenoh/ca.pem:ro
      - ./certs/zenoh/timescaler.pem:/certs/zenoh/timescaler.pem:ro
      - ./certs/zenoh/timescaler.key:/certs/zenoh/timescaler.key:ro
    healthcheck:
      <<: *healthcheck
      test: ["CMD", "deltaplan", "status", "--service", "timescaler", "--timeout", "5"]

  kinematics:
    <<: *deltaplan
    command: ["python", "-m", "services.kinematics"]
    environment: {<<: *env, DELTAPLAN_IDENTITY: kinematics}
    depends_on: *after-recorder
    volumes:
      - ./certs/zenoh/ca.pem:/certs/zenoh/ca.pem:ro
      - ./certs/zenoh/kinematics.pem:/certs/zenoh/kinematics.pem:ro
      - ./certs/zenoh/kinematics.key:/certs/zenoh/kinematics.key:ro
    healthcheck:
      <<: *healthcheck
      test: ["CMD", "deltaplan", "status", "--service", "kinematics", "--timeout", "5"]

  plc_gateway:
    <<: *deltaplan
    # --executed-file: the runs executed or aborted, never sent to the PLC again; on a volume so
    # that a new container remembers them (docs/security.md, "Replay is an observation tool")
    command: ["python", "-m", "services.plc_gateway", "--certs", "/certs",
              "--executed-file", "/state/plc_gateway.executed"]
    depends_on: *after-recorder
    volumes:
      - ./certs/gateway.der:/certs/gateway.der:ro
      - ./certs/gateway.key:/certs/gateway.key:ro
      - ./certs/server.der:/certs/server.der:ro
      - ./certs/zenoh/ca.pem:/certs/zenoh/ca.pem:ro
      - ./certs/zenoh/plc_gateway.pem:/certs/zenoh/plc_gateway.pem:ro
      - ./certs/zenoh/plc_gateway.key:/certs/zenoh/plc_gateway.key:ro
      - gateway_state:/state
    environment:
      <<: *env
      DELTAPLAN_IDENTITY: plc_gateway
      DELTAPLAN_PLC_ENDPOINT: ${DELTAPLAN_PLC_ENDPOINT:?set the PLC's opc.tcp:// endpoint (opc.tcp://plc_sim:4840 with --profile sim)}
      DELTAPLAN_PLC_PASSWORD: ${DELTAPLAN_PLC_PASSWORD:-}
    healthcheck:
      <<: *healthcheck
      test: ["CMD", "deltaplan", "status", "--service", "plc_gateway", "--timeout", "5"]

  console:
    <<: *deltaplan
    # Off loopback the console needs its users file (salted scrypt hashes; docs/security.md);
    # without certs/console-users compose stops at once naming the missing secret.  HTTPS:
    # see docs/security.md for the --tls-cert / --tls-key override.
    command: ["python", "-m", "services.console", "--host", "0.0.0.0", "--port", "8080",
              "--recordings", "/recordings", "--password-file", "/run/secrets/console_users"]
    environment: {<<: *env, DELTAPLAN_IDENTITY: console}
    depends_on:                        # the operator's first plan finds every stage up
      router:
        condition: service_started
      segmenter:
        condition: service_healthy
      timescaler:
        condition: service_healthy
      kinematics:
        condition: service_healthy
      plc_gateway:
        condition: service_healthy
    ports:
      - "${DELTAPLAN_CONSOLE_PORT:-8080}:8080"
    volumes:
      - recordings:/recordings:ro
      - ./certs/zenoh/ca.pem:/certs/zenoh/ca.pem:ro
      - ./certs/zenoh/console.pem:/certs/zenoh/console.pem:ro
      - ./certs/zenoh/console.key:/certs/zenoh/console.key:ro
    secrets:
      - console_users
    healthcheck:
      <<: *healthcheck
      test: ["CMD", "deltaplan", "status", "--service", "console", "--timeout", "5"]

  plc_sim:
    <<: *deltaplan
    profiles: ["sim"]
    depends_on: []
    # Secure OPC UA: certificates made by `deltaplan certs --out certs` (server.der /
    # server.key, trusting gateway.der) and the password from the environment.  Not on the bus:
    # its healthcheck is its OPC UA port accepting connections.
    command: ["python", "-m", "services.plc_sim", "--plc-endpoint", "opc.tcp://0.0.0.0:4840",
              "--certs", "/certs"]
    environment:
      DELTAPLAN_PLC_PASSWORD: ${DELTAPLAN_PLC_PASSWORD:-}
    volumes:
      - ./certs/server.der:/certs/server.der:ro
      - ./certs/server.key:/certs/server.key:ro
      - ./certs/gateway.der:/certs/gateway.der:ro
    expose:
      - "4840"
    healthcheck:
      <<: *healthcheck
      test: ["CMD", "python", "-c",
             "import socket; socket.create_connection(('127.0.0.1', 4840), 5).close()"]

volumes:
  recordings:
  gateway_state:

secrets:
  console_users:
    file: ./certs/console-users
