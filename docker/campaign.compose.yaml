# A campaign on a Dask cluster of ftc containers: one scheduler, workers (scale them with
# --scale worker=N, or start `dask worker tcp://SCHEDULER:8786` from this image on other
# hosts), and the campaign client, which writes results.jsonl and summary.md to ./out/campaign.
# Run: docker compose -f docker/campaign.compose.yaml up --scale worker=4 --abort-on-container-exit campaign
# The campaign is offline (no DDS), so the containers need only the scheduler's ports
# (8786 for tasks, 8787 for its dashboard).
x-ftc: &ftc
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: ftc:latest
  networks: [campaign]

services:
  scheduler:
    <<: *ftc
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786",
              "--dashboard-address", ":8787"]
    ports: ["8786:8786", "8787:8787"]
  worker:
    <<: *ftc
    # one single-threaded worker process per container: a scenario is one CPU-bound process
    command: ["dask", "worker", "tcp://scheduler:8786", "--nworkers", "1", "--nthreads", "1"]
    depends_on: [scheduler]
  campaign:
    <<: *ftc
    command: ["ros2", "run", "ftc_core", "ftc_campaign", "--spec",
              "/ftc/config/campaigns/robustness.yaml", "--out", "/out/campaign",
              "--scheduler", "tcp://scheduler:8786", "--quiet"]
    volumes: ["../out:/out"]
    depends_on: [worker]

networks:
  campaign: {}
