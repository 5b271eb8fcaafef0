# 1M calls of a closure with a captured value
def make(k):
    def add(a, b):
        return a + b * k
    return add


def run(n):
    add = make(1)
    s = 0
    i = 0
    while i < n:
        s = add(s, i % 3)
        i = i + 1
    return s


print(run(1000000))
