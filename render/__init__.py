"""magarro.render"""
