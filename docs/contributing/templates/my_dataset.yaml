# My dataset (template, docs/contributing/dataset.md): a few users swinging the arm smoothly, with a
# simulated watch IMU. Every knob is a field of armtrak_bench.datasets.my_dataset.MyDataset, with its
# docstring; this file sets only what deliberately differs from the class (# differs: why).
#   armtrak-bench dataset=my_dataset dataset.n_users=3
_target_: armtrak_bench.datasets.my_dataset.MyDataset
