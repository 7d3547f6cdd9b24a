"""The jamming task for MARL libraries: a batched TorchRL env and a BenchMARL task.

Optional: needs ``requirements-marl.txt`` (torchrl, tensordict, benchmarl). Nothing else in the
project imports this package, so the nodes and the core run without those libraries.
"""
