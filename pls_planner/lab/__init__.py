"""Offline tools the node never loads: the dataset generator, problem sets, scene families, the
planning benchmarks and the evaluation of PLS against its baselines."""
