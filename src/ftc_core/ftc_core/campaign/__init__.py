"""Campaigns: many offline scenarios drawn from a spec, run locally or on a Dask cluster."""
