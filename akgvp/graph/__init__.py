"""akgvp.graph"""
