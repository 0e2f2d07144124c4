"""akgvp.encoders"""
