"""Experiments reproduced with PyBuzz (emulated or real flights)."""
