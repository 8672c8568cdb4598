# The service on a Ray cluster (service/ray_app.py): `serve deploy deploy/ray/serve.yaml` on a running
# cluster, or `serve run deploy/ray/serve.yaml` to try it on one machine. Every node's image has the
# package installed from requirements/ray.txt (pip install --require-hashes -r requirements/ray.txt, then
# pip install --no-deps .). The args are settings (service/settings.py, docs/settings.md) and win over the
# nodes' FREEMOTION_* variables. Start the cluster's nodes with
# RAY_SERVE_HTTP_PROXY_CALLBACK_IMPORT_PATH=service.ray_proxy:proxy_middlewares in their environment, so
# that the proxy answers in the service's JSON errors and sends a request whose replica died to another
# (service/ray_proxy.py; `freemotion serve --ray` sets it itself).
# job_store: the Redis every replica shares its jobs in, so that a poll of /v1/jobs/{id} reaching any
# replica finds the job (service/job_store_redis.py); set it to your Redis, which must answer when the
# replicas start (one machine: `redis-server` and redis://127.0.0.1:6379/0).
proxy_location: EveryNode
http_options:
  host: 0.0.0.0
  port: 8000
applications:
  - name: freemotion
    route_prefix: /
    import_path: service.ray_app:build
    args:
      ray_min_replicas: 2
      ray_max_replicas: 16
      ray_target_ongoing_requests: 4
      threads: 1
      allowed_hosts: ["*"]
      job_store: redis://redis.example:6379/0
