# Pods follow the CPU: a motion is CPU-bound, so a pod near its 2 requested cores is a pod whose queue is
# growing. Past max_queue a pod answers 429 with Retry-After until the new pods are ready.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: freemotion
spec:
  scaleTargetRef: {apiVersion: apps/v1, kind: Deployment, name: freemotion}
  minReplicas: 2
  maxReplicas: 16
  metrics:
    - type: Resource
      resource:
        name: cpu
        target: {type: Utilization, averageUtilization: 70}
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
