# KubeRay RayJob: one mtbrl sweep on a Ray cluster that KubeRay creates for it and deletes after.
# docs/cluster.md says which command runs where. Before `kubectl apply -f` this file:
#
#   kubectl create secret generic mtbrl-ray-token --from-literal=auth_token=$(openssl rand -base64 32)
#   kubectl apply -f mtbrl-workspace-pvc.yaml     # a ReadWriteMany volume (NFS, EFS, Filestore)
#
# The image holds mtbrl and its dependencies (e.g. FROM rayproject/ray:2.61.0-py311, then
# `pip install <this repository>`); the driver runs on the head and ships the package to the
# workers itself (runtime_env py_modules). Every pod mounts the workspace at /shared.
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: mtbrl-ablations
spec:
  entrypoint: >-
    mtbrl sweep /opt/mtbrl/tune_configs/ablations.yaml --root /shared/mtbrl
    --storage /shared/mtbrl/runs/tune
  shutdownAfterJobFinishes: true
  ttlSecondsAfterFinished: 600
  submitterPodTemplate:
    spec:
      restartPolicy: Never
      containers:
        - name: submitter
          image: ghcr.io/<you>/mtbrl:latest
          env: &auth
            - name: RAY_AUTH_MODE
              value: token
            - name: RAY_AUTH_TOKEN
              valueFrom:
                secretKeyRef: {name: mtbrl-ray-token, key: auth_token}
  rayClusterSpec:
    rayVersion: "2.61.0"
    headGroupSpec:
      rayStartParams:
        num-cpus: "0"              # the head runs the driver, GCS and Tune; trials go to workers
      template:
        spec:
          containers:
            - name: ray-head
              image: ghcr.io/<you>/mtbrl:latest
              env: *auth
              resources:
                requests: {cpu: "2", memory: 8Gi}
                limits: {cpu: "2", memory: 8Gi}
              volumeMounts: [{name: workspace, mountPath: /shared}]
          volumes: &volumes
            - name: workspace
              persistentVolumeClaim: {claimName: mtbrl-workspace}
    workerGroupSpecs:
      - groupName: cpu
        replicas: 4
        minReplicas: 4
        maxReplicas: 4
        rayStartParams: {}
        template:
          spec:
            containers:
              - name: ray-worker
                image: ghcr.io/<you>/mtbrl:latest
                env: *auth
                resources:
                  requests: {cpu: "16", memory: 64Gi}
                  limits: {cpu: "16", memory: 64Gi}
                volumeMounts: [{name: workspace, mountPath: /shared}]
            volumes: *volumes
