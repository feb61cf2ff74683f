"""Lifting: grasp-force QP, lifting controllers' maths, perturbations, episodes and the lift evaluation."""
