"""The jamming task for MARL libraries: a batched TorchRL env and a BenchMARL task.

Optional: needs ``requirements-marl.txt`` (torchrl, tensordict, benchmarl). Only the command line
imports it, lazily (`jam marl`, `jam bench env`), so the nodes and the core run without those libraries.
"""
