"""Leaf helpers shared by every stage; they import nothing else of the package."""
