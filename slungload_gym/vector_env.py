"""placeholder"""
class SlungLoadVectorEnv:  # replaced below
    pass
