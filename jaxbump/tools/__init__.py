"""Around the solver: the command line, sweeps (local and on Dask), exports, figures, the exact
two-link oracle, scene generation, benchmarks and their peers, and the compilation cache."""
