# The skillweave stack as containers: the same processes `skillweave up` starts locally.
#
#   docker compose up --build -d        # router + robot, perception, skills, agent, recorder, viewer, web
#   open http://localhost:9090          # the rerun web viewer (the viewer bridge's live view)
#   docker compose logs web             # the page's address with its token (docs/web.md)
#   docker compose ps                   # health comes from each process's Zenoh liveliness token
#   skillweave --zenoh-config config/zenoh/clients/cli.json5 say "put the cracker box on the can"
#
# Every process is a Zenoh *client* of one router (explicit TCP, no multicast scouting) and
# authenticates with its own user; the router's access control (config/zenoh/acl.json5) lets
# only the agent and the command line (`cli`) command motion. See docs/deploy.md.
#
# Who owns the data: the processes run as SKILLWEAVE_UID:SKILLWEAVE_GID (default 1000:1000,
# the image's user). Before any of them starts, `volume-init` (root, one shot) hands ./skills,
# ./recordings and the calibration volume to that user, so they are writable even when the
# checkout (or Docker, creating a missing folder) made them root's. To keep the files yours:
#
#   SKILLWEAVE_UID=$(id -u) SKILLWEAVE_GID=$(id -g) docker compose up --build -d
#
# (or put both in a .env file beside this one). Every published port is bound to 127.0.0.1.

name: skillweave

x-build: &build
  context: .
  dockerfile: Dockerfile

x-skillweave: &skillweave
  image: skillweave:latest
  build: *build
  user: "${SKILLWEAVE_UID:-1000}:${SKILLWEAVE_GID:-1000}"
  init: true
  restart: unless-stopped
  stop_grace_period: 10s
  depends_on:
    router:
      condition: service_healthy
    volume-init:
      condition: service_completed_successfully
  networks: [bus]

x-env: &env
  SKILLWEAVE_ROBOT_ID: ${SKILLWEAVE_ROBOT_ID:-arm0}
  MUJOCO_GL: egl
  # a writable home for any SKILLWEAVE_UID (one without a passwd entry gets HOME=/)
  HOME: /tmp
  # each container mounts only its own credentials here (a list cannot be merged in YAML,
  # so every service spells its volumes)
  ZENOH_CONFIG: /etc/skillweave/zenoh.json5

x-health: &health
  interval: 10s
  timeout: 10s
  retries: 5
  start_period: 60s

services:
  # one shot, as root: the data folders belong to the user the processes run as (see the top)
  volume-init:
    image: skillweave:latest
    build: *build
    user: "0:0"
    entrypoint:
      - chown
      - -R
      - "${SKILLWEAVE_UID:-1000}:${SKILLWEAVE_GID:-1000}"
      - /app/skills
      - /app/recordings
      - /app/calibration
    command: []
    restart: "no"
    network_mode: none
    volumes:
      - ./skills:/app/skills
      - ./recordings:/app/recordings
      - calibration:/app/calibration

  router:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    command: ["--config", "/etc/zenoh/router.json5"]
    volumes:
      - ./config/zenoh/router.json5:/etc/zenoh/router.json5:ro
      - ./config/zenoh/users.txt:/etc/zenoh/users.txt:ro
    ports:
      - "127.0.0.1:7447:7447"   # the command line on the host reaches the bus through here
    environment:
      RUST_LOG: info
    healthcheck:
      # the image is Alpine-based (busybox netstat); the router is healthy once it listens
      test: ["CMD-SHELL", "netstat -ltn | grep -q ':7447 '"]
      interval: 5s
      timeout: 3s
      retries: 10
      start_period: 5s
    networks: [bus]

  robot:
    <<: *skillweave
    command: ["robot", "serve"]
    environment: *env
    volumes:
      - ./config/zenoh/clients/robot.json5:/etc/skillweave/zenoh.json5:ro
      - ./skills:/app/skills
      - ./recordings:/app/recordings
    healthcheck:
      <<: *health
      test: ["CMD", "skillweave", "health", "robot", "--timeout", "3"]

  perception:
    <<: *skillweave
    command: ["perception"]
    environment: *env
    volumes:
      - ./config/zenoh/clients/perception.json5:/etc/skillweave/zenoh.json5:ro
      - ./skills:/app/skills
      - ./recordings:/app/recordings
      - calibration:/app/calibration   # hand-eye calibration survives restarts (made on first start)
    healthcheck:
      <<: *health
      test: ["CMD", "skillweave", "health", "perception", "--timeout", "3"]

  skills:
    <<: *skillweave
    command: ["skills", "serve"]
    environment: *env
    volumes:
      - ./config/zenoh/clients/skills.json5:/etc/skillweave/zenoh.json5:ro
      - ./skills:/app/skills
      - ./recordings:/app/recordings
    healthcheck:
      <<: *health
      test: ["CMD", "skillweave", "health", "skills", "--timeout", "3"]

  agent:
    <<: *skillweave
    command: ["agent"]
    environment: *env
    volumes:
      - ./config/zenoh/clients/agent.json5:/etc/skillweave/zenoh.json5:ro
      - ./skills:/app/skills
      - ./recordings:/app/recordings
    healthcheck:
      <<: *health
      test: ["CMD", "skillweave", "health", "agent", "--timeout", "3"]

  recorder:
    <<: *skillweave
    command: ["recorder"]
    environment: *env
    volumes:
      - ./config/zenoh/clients/recorder.json5:/etc/skillweave/zenoh.json5:ro
      - ./skills:/app/skills
      - ./recordings:/app/recordings
    healthcheck:
      <<: *health
      test: ["CMD", "skillweave", "health", "recorder", "--timeout", "3"]

  viewer:
    <<: *skillweave
    command: ["view", "--serve", "--web-port", "9090", "--grpc-port", "9876", "--public-host", "localhost"]
    environment: *env
    volumes:
      - ./config/zenoh/clients/viewer.json5:/etc/skillweave/zenoh.json5:ro
      - ./skills:/app/skills
      - ./recordings:/app/recordings
    ports:
      - "127.0.0.1:9090:9090"   # rerun web viewer (HTTP), this machine only, like the router
      - "127.0.0.1:9876:9876"   # rerun gRPC: the web viewer in the browser streams the data from here
    healthcheck:
      <<: *health
      test: ["CMD", "skillweave", "health", "viewer", "--timeout", "3"]

  # the page (docs/web.md): inside the container it listens on every interface, so it wants a
  # token on every request: SKILLWEAVE_WEB_TOKEN (here or in .env; 16+ characters), else one
  # made at start (`docker compose logs web` shows the address with it). It writes nothing:
  # the data folders are mounted read-only.
  web:
    <<: *skillweave
    command: ["web"]   # as `skillweave up` runs it; the bind address and port come from the environment
    environment:
      <<: *env
      SKILLWEAVE_WEB_HOST: 0.0.0.0     # inside the container; published on the host's loopback below
      SKILLWEAVE_WEB_HTTP_PORT: "8080"
      SKILLWEAVE_WEB_TOKEN: ${SKILLWEAVE_WEB_TOKEN:-}
    volumes:
      - ./config/zenoh/clients/web.json5:/etc/skillweave/zenoh.json5:ro
      - ./skills:/app/skills:ro
      - ./recordings:/app/recordings:ro
    ports:
      - "127.0.0.1:8080:8080"   # the page, this machine only (publish it wider only with a token you chose)
    healthcheck:
      <<: *health
      test: ["CMD", "skillweave", "health", "web", "--timeout", "3"]

networks:
  bus: {}

volumes:
  calibration: {}
