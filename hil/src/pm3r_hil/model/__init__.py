"""The reference model (host/, double precision) through its C ABI: the binding, the ctypes
mirror of the machine parameters, the readers of `pm3r-ref simulate`'s output, motor work from
sampled power."""
