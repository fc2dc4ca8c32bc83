"""localization/plane"""
