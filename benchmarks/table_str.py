# 200k string keys "k0".."k199999" built first, then inserted and looked up
def run(n):
    keys = {}
    i = 0
    while i < n:
        keys[i] = "k" + str(i)
        i = i + 1
    t = {}
    i = 0
    while i < n:
        t[keys[i]] = i % 1000
        i = i + 1
    s = 0
    i = 0
    while i < n:
        s = s + t[keys[i]]
        i = i + 1
    return s


print(run(200000))
