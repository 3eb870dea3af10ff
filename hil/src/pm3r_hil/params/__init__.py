"""The drives' parameter service from the host: the index table (generated from
tools/machine_schema.py) and the segmented transfer of a set (docs/params.md)."""
