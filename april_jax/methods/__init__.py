"""The methods: the APRIL loop, the experts and teachers that answer it, IRL and its
reference policies, and the baselines (CMA-ES, one-bit)."""
