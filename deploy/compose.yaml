# One training run on one box: a coordinator, two Rust workers and one Python worker. From the repository root:
#   docker compose -f deploy/compose.yaml up --build            # CartPole-v1 on gprl's native environments
#   GPRL_ENV=InvertedPendulum-v5 docker compose -f deploy/compose.yaml up --build   # MuJoCo, on the Python worker
# The run directory is the `runs` volume (`docker compose -f deploy/compose.yaml cp coordinator:/runs/run .`);
# Prometheus metrics are on http://127.0.0.1:9100/metrics.
#
# A run uses one implementation of its environment, and jobs go only to workers that registered exactly it: the
# Rust workers serve gprl's native environments (CartPole-v1, Acrobot-v1, ...), the Python worker gymnasium's
# (MuJoCo, Box2D, or a native id with GPRL_ENV_IMPL=gymnasium). The Python worker advertises GPRL_ENV with --env,
# so in a native run it registers and waits instead of refusing the run; the workers of the other kind stay idle
# and exit 0 with the run.
#
# Restarts: the coordinator starts through gprl-train-or-resume, so after a crash (restart: on-failure) it resumes
# its checkpoint from the volume; `docker compose stop` makes it checkpoint and tell the workers to stop.
name: gprl

x-worker: &worker
  restart: on-failure
  depends_on:
    token:
      condition: service_completed_successfully
    coordinator:
      condition: service_healthy
  volumes:
    - token:/secrets:ro
  read_only: true
  cap_drop: [ALL]
  security_opt: [no-new-privileges:true]

services:
  # Writes a random token into the `token` volume once; the coordinator and every worker read it from there, so
  # no worker outside this project can join the run.
  token:
    image: gprl-coordinator:dev
    build:
      context: ..
      dockerfile: deploy/docker/rust.Dockerfile
      target: coordinator
    entrypoint: [/bin/sh, -c]
    command:
      - test -s /secrets/token || (umask 077; head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n' > /secrets/token)
    volumes:
      - token:/secrets

  coordinator:
    image: gprl-coordinator:dev
    build:
      context: ..
      dockerfile: deploy/docker/rust.Dockerfile
      target: coordinator
    restart: on-failure
    depends_on:
      token:
        condition: service_completed_successfully
    # gprl-train-or-resume is the image's entrypoint; these are its `gprl train` flags.
    command:
      - --env
      - ${GPRL_ENV:-CartPole-v1}
      - --env-impl
      - ${GPRL_ENV_IMPL:-auto}
      - --listen
      - 0.0.0.0:50051
      - --local-workers
      - "0"
      - --token-file
      - /secrets/token
      - --metrics
      - 0.0.0.0:9100
    environment:
      GPRL_RUN_DIR: /runs/run
    ports:
      - 127.0.0.1:9100:9100
    volumes:
      - runs:/runs
      - token:/secrets:ro
    # The image's HEALTHCHECK (gprl-health on the gRPC health service) is what the workers wait for.
    stop_grace_period: 60s
    read_only: true
    cap_drop: [ALL]
    security_opt: [no-new-privileges:true]

  rust-worker:
    <<: *worker
    image: gprl-worker:dev
    build:
      context: ..
      dockerfile: deploy/docker/rust.Dockerfile
      target: worker
    command:
      - --coordinator
      - http://coordinator:50051
      - --slots
      - ${GPRL_RUST_SLOTS:-2}
      - --token-file
      - /secrets/token
      - --reconnect-timeout
      - "60"
    deploy:
      replicas: 2
      resources:
        limits:
          # One core per slot: simulation is CPU-bound, and more slots than cores only queue.
          cpus: ${GPRL_RUST_SLOTS:-2}

  python-worker:
    <<: *worker
    image: gprl-py-worker:dev
    build:
      context: ..
      dockerfile: deploy/docker/python.Dockerfile
    command:
      - --coordinator
      - http://coordinator:50051
      - --procs
      - ${GPRL_PY_PROCS:-2}
      - --env
      - ${GPRL_ENV:-CartPole-v1}
      - --token-file
      - /secrets/token
      - --reconnect-timeout
      - "60"
    # multiprocessing's forkserver keeps its socket in /tmp; everything else is read-only.
    tmpfs:
      - /tmp
    deploy:
      replicas: 1
      resources:
        limits:
          cpus: ${GPRL_PY_PROCS:-2}

volumes:
  runs:
  token:
