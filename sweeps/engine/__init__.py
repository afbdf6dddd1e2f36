"""The batch engine: missions, the batched programs and their cache, devices and sharding."""
