# No faults: the clean dataset (its version and result keys are the base dataset's).
name: none
seed: 0
transforms: []
