"""Adapters between the tracker's arrays and other libraries' detection types."""
