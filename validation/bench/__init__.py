"""Speed: the benchmark, its peers, profiling, the compile and PTX checks, and the GPU run scripts.

``python -m validation.bench`` runs the benchmark (``benchmark``); every other tool here is a module with
its own ``python -m validation.bench.NAME`` command line.
"""
