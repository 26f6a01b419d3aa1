# A KubeRay RayJob: one bootstrapping run on a Ray cluster that KubeRay (>= 1.7, Ray 2.61)
# creates for it and removes when the run ends.
#   kubectl create secret generic boss-ray-token --from-literal=auth_token=$(openssl rand -hex 32)
#   kubectl apply -f deploy/rayjob.yaml
#   kubectl logs -f job/boss-bootstrap            # the driver's output (KubeRay's submitter)
# Fill in: BOSS_IMAGE (an image with this repository and its .venv at /opt/boss, e.g. built by
# running ./install.sh in a python:3.11 image) and the shared volume `boss-runs` (a
# ReadWriteMany PersistentVolumeClaim: every pod writes episode logs into the run directory).
# The run is retried up to backoffLimit times; --resume-auto makes a retry continue the run
# from its checkpoint and logs instead of starting again.
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: boss-bootstrap
spec:
  entrypoint: >-
    /opt/boss/.venv/bin/python /opt/boss/deploy/submit.py
    --checkpoint /shared/pretrain/checkpoints/latest.pt --out /shared/runs/boss
    --num-workers 8 --num-learners 2 --num-env-steps 500000 --resume-auto
  backoffLimit: 3
  shutdownAfterJobFinishes: true
  ttlSecondsAfterFinished: 600
  rayClusterSpec:
    rayVersion: "2.61.0"
    # Ray's token authentication on every pod, the token from the secret above
    authOptions:
      mode: token
      secretName: boss-ray-token
    headGroupSpec:
      # a ClusterIP service only: the dashboard (which KubeRay's submitter needs) is not
      # exposed outside the cluster; reach it with kubectl port-forward
      serviceType: ClusterIP
      rayStartParams:
        num-cpus: "4"  # the driver, the learner (pinned here) and spare
      template:
        spec:
          containers:
            - name: ray-head
              image: BOSS_IMAGE
              env:
                - name: BOSS_HOME
                  value: /opt/boss
                - name: HF_HUB_OFFLINE
                  value: "1"
              resources:
                requests: {cpu: "4", memory: 16Gi}
                limits: {cpu: "4", memory: 16Gi}
              volumeMounts:
                - {name: boss-runs, mountPath: /shared}
          volumes:
            - name: boss-runs
              persistentVolumeClaim: {claimName: boss-runs}
    workerGroupSpecs:
      - groupName: rollout
        replicas: 2
        minReplicas: 2
        maxReplicas: 4
        rayStartParams:
          # rollout workers (1 CPU each), LLM replicas (--llm.n-threads each) and learner
          # ranks after the first (1 CPU each, spread over the nodes by a placement group)
          num-cpus: "8"
        template:
          spec:
            containers:
              - name: ray-worker
                image: BOSS_IMAGE
                env:
                  - name: BOSS_HOME
                    value: /opt/boss
                  - name: HF_HUB_OFFLINE
                    value: "1"
                resources:
                  requests: {cpu: "8", memory: 16Gi}
                  limits: {cpu: "8", memory: 16Gi}
                volumeMounts:
                  - {name: boss-runs, mountPath: /shared}
            volumes:
              - name: boss-runs
                persistentVolumeClaim: {claimName: boss-runs}
