"""Validation of shield_ik_core: the MuJoCo virtual prototype and the paper's figures."""
