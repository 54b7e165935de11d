"""Tables and figures from stored results: ablations, the fault table, the paper report, benchmarks."""
