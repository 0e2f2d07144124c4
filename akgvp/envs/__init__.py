"""akgvp.envs"""
