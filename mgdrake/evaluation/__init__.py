"""Evaluations: pre-grasp quality (``pregrasp``), the floating-hand lift protocol (``lift``)
and the end-to-end arm pipeline (``end_to_end``)."""
