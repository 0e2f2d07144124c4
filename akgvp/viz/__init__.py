"""akgvp.viz"""
