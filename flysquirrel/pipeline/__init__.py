"""`flysquirrel reproduce`'s pipeline: stages that talk through files in one run folder."""
