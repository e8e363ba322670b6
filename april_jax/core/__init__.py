"""The core of an APRIL iteration: policy, rollouts, behaviour (sensorimotor clusters),
the true-performance evaluation and the self-training ES."""
