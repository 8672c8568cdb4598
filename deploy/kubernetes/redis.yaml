# The job store the FreeMotion pods share (FREEMOTION_JOB_STORE in deployment.yaml): one Redis, so that a
# poll of /v1/jobs/{id} reaching any pod finds the job, whichever pod runs it (service/job_store_redis.py).
# It holds the jobs of the last job_ttl seconds (600 by default), results included, in memory only: a restart
# of this pod loses them, a restart of a FreeMotion pod does not. Size its memory for max_jobs results (a
# 4-second one-person motion is about 100 kB as JSON, a long many-person one megabytes); past maxmemory
# Redis refuses writes and new jobs get 503, rather than evicting running jobs' leases.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: freemotion-redis
  labels: {app: freemotion-redis}
spec:
  replicas: 1
  selector:
    matchLabels: {app: freemotion-redis}
  template:
    metadata:
      labels: {app: freemotion-redis}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 999}
      containers:
        - name: redis
          image: redis:7.4-alpine
          args: ["--save", "", "--appendonly", "no", "--maxmemory", "768mb", "--maxmemory-policy", "noeviction"]
          ports:
            - {name: redis, containerPort: 6379}
          resources:
            requests: {cpu: 250m, memory: 256Mi}
            limits: {cpu: "1", memory: 1Gi}
          readinessProbe:
            exec: {command: ["redis-cli", "ping"]}
            periodSeconds: 5
          livenessProbe:
            tcpSocket: {port: redis}
            periodSeconds: 10
---
apiVersion: v1
kind: Service
metadata:
  name: freemotion-redis
spec:
  selector: {app: freemotion-redis}
  ports:
    - {name: redis, port: 6379, targetPort: redis}
