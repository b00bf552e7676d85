# A direx sweep as a Kubernetes Indexed Job, and the merge as a second Job that waits for
# every part. Both mount one ReadWriteMany volume for the parts and the merged output.
#
#   kubectl apply -f docs/cluster/sweep-job.yaml
#   kubectl wait --for=condition=complete job/direx-merge --timeout=30m
#
# The image must contain `direx` (e.g. built with `cargo install --path .`); replace
# `direx:latest` with yours. `--shard auto` reads JOB_COMPLETION_INDEX, which Kubernetes
# sets for an Indexed Job, and `--shards` must equal `completions`.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: direx-parts
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: direx-sweep
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: direx:latest
          resources:
            requests:
              cpu: "2"
          command: ["/bin/sh", "-c"]
          args:
            - >-
              direx sweep viapoint --learner pi2
              --grid sigma=5,10,20,40 --grid n_best=3,5,10
              --series 15 --iterations 100 --at 10,100
              --shard auto --shards 4 --threads 2
              --out /parts/$JOB_COMPLETION_INDEX
          volumeMounts:
            - name: parts
              mountPath: /parts
      volumes:
        - name: parts
          persistentVolumeClaim:
            claimName: direx-parts
---
apiVersion: batch/v1
kind: Job
metadata:
  name: direx-merge
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: direx:latest
          command: ["/bin/sh", "-c"]
          args:
            - >-
              until [ -f /parts/0/partial.json ] && [ -f /parts/1/partial.json ] &&
              [ -f /parts/2/partial.json ] && [ -f /parts/3/partial.json ]; do sleep 10; done;
              direx merge /parts/merged /parts/0 /parts/1 /parts/2 /parts/3
          volumeMounts:
            - name: parts
              mountPath: /parts
      volumes:
        - name: parts
          persistentVolumeClaim:
            claimName: direx-parts
