# Acceptance filters loose enough that a tiny synthesis budget stores records (the exact-PN
# filter of the measurement still applies): tests/test_synthesize_resume.py and
# test_synthesize_ray.py, and benchmarks/bench_ray_scale.py --config.
accept_force_closure: 1000.0
accept_contact_distance: 0.05
accept_penetration: 0.05
accept_self_penetration: 0.05
accept_table: 0.05
