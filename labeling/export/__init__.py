"""Exports of a built dataset to other training layouts (PULP-Dronet v3)."""
