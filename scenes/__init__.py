"""magarro.scenes"""
