"""akgvp.rl"""
