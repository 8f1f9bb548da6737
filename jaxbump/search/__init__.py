"""A solve from start to result: the runs, the configuration DP (cluster optimization), the
candidate pool and its gradient refinement, the exact choice, checkpoints and result.json."""
