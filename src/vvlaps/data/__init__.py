"""Datasets: demonstrations in LIBERO's hdf5 layout; rollout datasets for value heads."""
