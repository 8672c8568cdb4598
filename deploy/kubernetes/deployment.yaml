# FreeMotion on Kubernetes: the serving image (the repo's Dockerfile) as a Deployment behind a Service.
# Each pod is one process with its own onnxruntime sessions, lanes and batchers; the Service spreads
# requests over the pods and the HorizontalPodAutoscaler (autoscaler.yaml) adds pods under load. The pods
# share their jobs in the Redis of redis.yaml, so a poll may reach any pod.
#   docker build -t registry.example/freemotion:0.1.0 . && docker push registry.example/freemotion:0.1.0
#   kubectl apply -f deploy/kubernetes/
apiVersion: apps/v1
kind: Deployment
metadata:
  name: freemotion
  labels: {app: freemotion}
spec:
  replicas: 2
  selector:
    matchLabels: {app: freemotion}
  template:
    metadata:
      labels: {app: freemotion}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001}
      # In-flight motions may take request_timeout; SIGTERM drains them for drain_timeout first.
      terminationGracePeriodSeconds: 45
      containers:
        - name: freemotion
          image: registry.example/freemotion:0.1.0
          ports:
            - {name: http, containerPort: 8000}
          env:
            # Behind the Service every Host header is the cluster's: answer them all (the DNS-rebinding
            # guard matters on a developer's machine, not behind an ingress).
            - {name: FREEMOTION_ALLOWED_HOSTS, value: '["*"]'}
            # One onnxruntime thread per requested core.
            - {name: FREEMOTION_THREADS, value: "2"}
            - {name: FREEMOTION_DRAIN_TIMEOUT, value: "30"}
            # Jobs in the shared Redis (redis.yaml): a job made on one pod is polled, fetched and deleted on
            # any; a pod that dies fails its running jobs within the lease (503: send again). The Redis
            # must answer when a pod starts, or the pod exits and Kubernetes starts it again.
            - {name: FREEMOTION_JOB_STORE, value: "redis://freemotion-redis:6379/0"}
            - {name: FREEMOTION_JOB_LEASE, value: "10"}
          resources:
            requests: {cpu: "2", memory: 1Gi}
            limits: {cpu: "2", memory: 2Gi}
          # Ready once the bundle is loaded and verified (503 before): no traffic to a loading pod.
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
            failureThreshold: 2
          # Alive while the process serves; restarted if it stops answering.
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            initialDelaySeconds: 30
            periodSeconds: 10
            failureThreshold: 3
          startupProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
            failureThreshold: 24
---
apiVersion: v1
kind: Service
metadata:
  name: freemotion
spec:
  selector: {app: freemotion}
  ports:
    - {name: http, port: 80, targetPort: http}
