# 10M iterations of float arithmetic (results exact in float32 and double)
def run(n):
    x = 0.0
    y = 0.0
    i = 0
    while i < n:
        x = x + 0.5
        y = y * 0.5 + 1.0
        i = i + 1
    return x + y


print("%f" % run(10000000))
