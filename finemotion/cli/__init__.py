"""The command line (``finemotion``), the demo and the pictures."""
