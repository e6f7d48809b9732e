"""magarro.ontology"""
