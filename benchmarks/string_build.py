# 200k short strings built from numbers, then one string grown 5000 times
def run(n):
    total = 0
    i = 0
    while i < n:
        total = total + len("item" + str(i))
        i = i + 1
    s = ""
    i = 0
    while i < 5000:
        s = s + "x"
        i = i + 1
    return total + len(s)


print(run(200000))
