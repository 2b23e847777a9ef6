"""The reproduction report of Costigan, Prasad & McDonnell (2014): verdict rules (rules.py)."""
