"""The genetic algorithm: settings and presets, the array operators on one chromosome, the
batched evaluation of a population, the compiled generation and the run over chunks."""
