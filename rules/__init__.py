"""magarro.rules"""
