"""`formation-env train`: SB3 on the vector env (module `train`, needs the `rl` extra; `arguments` does not)."""
