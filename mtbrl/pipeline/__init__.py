"""Ray: stage 0-1 remote tasks and the artifact cache, the stage-2 loop for Train, Tune or
in-process runs, results tables and sweeps. The only layer that imports ray."""
