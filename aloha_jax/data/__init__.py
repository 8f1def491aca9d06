"""Demonstration data: `demos` (expert rollouts written as demos.npz), `dataset` (training
windows and a jittable sampler), `normalize` (statistics that travel with a policy),
`chunk_labels` (chunk-size labels for adaptive chunking)."""
