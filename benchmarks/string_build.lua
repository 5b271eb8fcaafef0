-- 200k short strings built from numbers, then one string grown 5000 times
local function run(n)
  local total = 0
  local i = 0
  while i < n do
    total = total + #("item" .. tostring(i))
    i = i + 1
  end
  local s = ""
  i = 0
  while i < 5000 do
    s = s .. "x"
    i = i + 1
  end
  return total + #s
end
print(run(200000))
