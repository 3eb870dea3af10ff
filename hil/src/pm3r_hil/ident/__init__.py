"""pm3r-ident: a machine's dynamic parameters from a closed-loop run (identify) and the fit
constrained to physical values (physfit); docs/identification.md."""
