# The factory as a Kubernetes indexed Job: completion index I of N builds
# `pcmf build --part I/N` into one store on a shared volume (ReadWriteMany). A pod that
# fails or is evicted is retried by the Job and redoes only its unfinished shards.
#   kubectl apply -f tools/cluster/k8s-build.yaml
# Set the image (one with pcmf and tools/cluster/ at /opt/pcm-factory), the claim holding
# the data and the output, the config path, and N in both `completions` and PCMF_PARTS.
apiVersion: batch/v1
kind: Job
metadata:
  name: pcmf-build
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: build
          image: registry.example.org/pcm-factory:latest
          command: ["/bin/bash", "-c"]
          args:
            - /opt/pcm-factory/tools/cluster/build-part.sh "$PCMF_CONFIG" "$PCMF_OUT" "$JOB_COMPLETION_INDEX" "$PCMF_PARTS" "$PCMF_THREADS"
          env:
            - name: PCMF_PARTS
              value: "16"
            - name: PCMF_THREADS
              value: "8"
            - name: PCMF_CONFIG
              value: /data/configs/paper-mix.toml
            - name: PCMF_OUT
              value: /data/stores/paper-mix.zarr
          resources:
            requests: { cpu: "8", memory: 16Gi }
            limits: { cpu: "8", memory: 16Gi }
          volumeMounts:
            - { name: data, mountPath: /data }
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: pcmf-data }
