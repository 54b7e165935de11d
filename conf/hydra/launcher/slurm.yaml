# A SLURM cluster through submitit (hydra-submitit-launcher): one SLURM job per sweep job.
#   armtrak-bench -m +experiment=grid hydra/launcher=slurm hydra.launcher.partition=cpu
# Every field of hydra_plugins.hydra_submitit_launcher.config.SlurmQueueConf can be overridden;
# results go to the shared results_dir, so a cancelled array resumes by resubmitting it.
defaults:
  - submitit_slurm

timeout_min: 120            # per job; how long a suite job takes: docs/experiments.md
cpus_per_task: 1            # the decoders are single-threaded
mem_gb: 8                   # the HMM refuses lattices over estimator.memory_budget_gb (4 GB)
tasks_per_node: 1
nodes: 1
partition: null             # set your partition, e.g. hydra.launcher.partition=cpu
array_parallelism: 64       # most jobs of one sweep running at once
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
