"""Injury criteria of the occupant (SAE J211 filters, a3ms, chest deflection, VC, CTI)."""
