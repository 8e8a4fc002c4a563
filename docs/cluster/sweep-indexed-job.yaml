# A sweep of the shipped image across a Kubernetes cluster: an Indexed Job
# of 8 pods, each running one shard (`--shard auto/8` takes its index from
# JOB_COMPLETION_INDEX; Kubernetes gives no count, so it is written here and
# must equal `completions`). The results go to a shared volume, one folder
# per shard; a last step merges them:
#   sledge-bench sweep campaigns/sweep-product.toml --merge /results/shard-*
#
# kubectl apply -f docs/cluster/sweep-indexed-job.yaml
apiVersion: batch/v1
kind: Job
metadata:
  name: sledge-sweep
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimit: 16            # a shard that dies is rerun as is: its runs are the same
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: sweep
          # An image with sledge-bench installed (`cargo install --locked
          # --path host/bench`) and the campaign files under /sledge.
          image: registry.example.invalid/sledge-bench:latest
          workingDir: /sledge
          command: ["/bin/sh", "-c"]
          args:
            - >-
              exec sledge-bench sweep campaigns/sweep-product.toml
              --shard auto/8 --threads 2 --worst 0
              --out /results/shard-$(JOB_COMPLETION_INDEX)
          resources:
            requests: { cpu: "2", memory: 1Gi }
          volumeMounts:
            - { name: results, mountPath: /results }
      volumes:
        - name: results
          persistentVolumeClaim: { claimName: sledge-results }
