# Your own watch recordings in the project's recording format (docs/recording_format.md).
# Check a folder first:   python -m armtrak_bench.commands.validate /path/to/recordings
# Then run:               armtrak-bench dataset=recorded dataset.path=/path/to/recordings
# Knobs are documented on armtrak_bench.datasets.recorded.RecordedDataset.
# Knobs left out take the class defaults; this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.datasets.recorded.RecordedDataset
