"""The end-to-end pipeline of ``apps/plan_and_lift.py``: propose, reach, lift."""
