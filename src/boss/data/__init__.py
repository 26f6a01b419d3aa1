"""Datasets: generation, on-disk layout and loading."""
