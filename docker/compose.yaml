# One field trial: `docker compose -f docker/compose.yaml up --build`.
# Logs land in ./flightlogs on the host; override the trial with e.g.
#   docker compose -f docker/compose.yaml run --rm trial fly missions/spiral_8.yaml --speed 5 --policy expert
services:
  trial:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: fieldbci:0.1.0
    command: ["fly", "missions/spiral_5.yaml", "--speed", "5", "--log", "flightlogs/compose-spiral5.mcap"]
    volumes:
      - ../flightlogs:/app/flightlogs
    # Stop with SIGINT so the swarm lands and the log closes (fieldbci fly's Ctrl-C path).
    stop_signal: SIGINT
    stop_grace_period: 60s
    cpus: "2"
