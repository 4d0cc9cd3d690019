# SLURM array jobs through submitit (hydra-submitit-launcher), one job per sweep point:
#   python -m experiments.run -m hydra/launcher=slurm hydra.launcher.partition=gpu \
#       experiment=montecarlo seed=0,1,2,3
# One task per job: a single JAX process sees every GPU of its node and shards the
# Monte Carlo batch over them (jaxloc.sharding), so raise gpus_per_node (and
# cpus_per_task, mem_gb) together for bigger batches. Check with --cfg hydra first.
defaults:
  - submitit_slurm

# Placeholder: your cluster's partition (null: the cluster's default partition).
partition: null
# account: null   # set hydra.launcher.account=NAME where the cluster requires one
timeout_min: 60
nodes: 1
tasks_per_node: 1
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 32
# At most this many array tasks run at once.
array_parallelism: 16
name: jaxloc-${experiment.name}
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
# Extra sbatch options, e.g. {mail-type: END, mail-user: you@example.org}.
additional_parameters: {}
