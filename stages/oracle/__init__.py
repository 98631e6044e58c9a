"""The oracle agent: follows the true shortest path (privileged), the benchmark's upper bound."""
