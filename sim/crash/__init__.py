"""The crash inputs and the open-loop runs: pulses, restraints, baselines, the trace of a run."""
