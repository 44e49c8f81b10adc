"""The benchmarks: ``python -m bench list`` names them; each writes its JSON under bench/results/."""
