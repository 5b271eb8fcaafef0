# 10M iterations of integer arithmetic on locals
def run(n):
    s = 0
    i = 0
    while i < n:
        s = s + i % 7
        i = i + 1
    return s


print(run(10000000))
