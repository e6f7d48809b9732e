"""FIPA interaction protocols as pure state tables."""
