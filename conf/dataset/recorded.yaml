# Your own watch recordings in the project's recording format (docs/recording_format.md).
# Check a folder first:   python -m armtrak_bench.validate /path/to/recordings
# Then run:               armtrak-bench dataset=recorded dataset.path=/path/to/recordings
# Knobs are documented on armtrak_bench.datasets.recorded.RecordedDataset.
_target_: armtrak_bench.datasets.recorded.RecordedDataset
path: ""                  # REQUIRED: a recording folder (holds meta.json) or a folder of them
max_gap_s: 0.1            # a longer gap between samples is an error
max_jitter: 0.25          # warn when the interval std exceeds this fraction of the median interval
min_duration_s: 2.0       # shorter recordings are refused
crop_to_truth: true       # cut the IMU streams to the ground truth's span
