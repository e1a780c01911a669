"""Scripts that reproduce the paper's figures and claims, and the benchmarks."""
