# Ray cluster launcher (`ray up`) for mtbrl sweeps on machines you already have (SSH access,
# one shared file system). Every command that runs on a node is written out below; see
# docs/cluster.md for the order of the steps and which machine runs which command.
#
#   on your machine:  ray get-auth-token --generate          # once: ~/.ray/auth_token
#                     ray up docs/cluster/mtbrl-cluster.yaml
#                     RAY_AUTH_MODE=token ray job submit --address http://<head_ip>:8265 -- \
#                         mtbrl sweep tune_configs/ablations.yaml --root /shared/mtbrl
#
# On a cloud, replace `provider` by that cloud's (e.g. type: aws with available_node_types)
# and keep file_mounts, setup_commands and the start commands as they are.
cluster_name: mtbrl

provider:
  type: local
  head_ip: 10.0.0.10            # your head machine
  worker_ips: [10.0.0.11, 10.0.0.12]

auth:
  ssh_user: ubuntu
  ssh_private_key: ~/.ssh/id_rsa

# Token authentication: the same token on every node (Ray reads ~/.ray/auth_token; the
# launcher copies yours there) and RAY_AUTH_MODE=token in every `ray start` below.
file_mounts:
  ~/.ray/auth_token: ~/.ray/auth_token

# Every node needs mtbrl's dependencies; the code itself reaches workers from the driver
# (mtbrl ships its package folder as the job's runtime_env py_modules), so the head, where the
# driver runs, is the only node that needs this checkout.
setup_commands:
  - python3 -m pip install -q "mtbrl @ git+https://github.com/<you>/mtbrl.git"
  # the workspace (--root): the same shared file system at the same path on every node
  - test -d /shared/mtbrl || (sudo mkdir -p /shared && sudo mount -t nfs 10.0.0.5:/export/mtbrl /shared && mkdir -p /shared/mtbrl)

head_start_ray_commands:
  - ray stop
  - RAY_AUTH_MODE=token ray start --head --port=6379 --dashboard-host=0.0.0.0 --autoscaling-config=~/ray_bootstrap_config.yaml

worker_start_ray_commands:
  - ray stop
  - RAY_AUTH_MODE=token ray start --address=$RAY_HEAD_IP:6379
