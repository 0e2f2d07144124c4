"""akgvp.harness"""
