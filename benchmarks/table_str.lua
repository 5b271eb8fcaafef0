-- 200k string keys "k0".."k199999" built first, then inserted and looked up
local function run(n)
  local keys = {}
  local i = 0
  while i < n do
    keys[i] = "k" .. tostring(i)
    i = i + 1
  end
  local t = {}
  i = 0
  while i < n do
    t[keys[i]] = i % 1000
    i = i + 1
  end
  local s = 0
  i = 0
  while i < n do
    s = s + t[keys[i]]
    i = i + 1
  end
  return s
end
print(run(200000))
