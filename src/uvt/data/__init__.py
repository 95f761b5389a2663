"""Demonstration data: HDF5 files, chunked samples, normalisation, LightningDataModule."""
