"""frontend/enhance"""
