"""Simulator-free stand-ins for the fast test tier (`make test-fast`): see `fakes.bandit`."""
